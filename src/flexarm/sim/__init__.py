"""Sampled-data closed-loop simulation: runner, sensors, results."""

from flexarm.flexjoint.disturbances import CoulombFriction, TorqueDisturbance
from flexarm.sim.batch import simulate_batch
from flexarm.sim.loop import ClosedLoop, fastest_mode
from flexarm.sim.result import Result
from flexarm.sim.runner import simulate
from flexarm.sim.sensors import LowPass, Sensors

__all__ = ["ClosedLoop", "CoulombFriction", "LowPass", "Result", "Sensors", "TorqueDisturbance",
           "fastest_mode", "simulate", "simulate_batch"]
