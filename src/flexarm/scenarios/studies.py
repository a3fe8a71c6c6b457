"""Case functions for sweeps (:func:`flexarm.sweep.sweep`): one sample dict -> one Scenario.

They live in the package so that Dask workers can import them.
"""

from __future__ import annotations

from flexarm.control import MotorPD, RigidComputedTorque
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis
from flexarm.scenarios import Scenario
from flexarm.trajectories import cartesian_square

LAWS = ("pd", "computed_torque")


def square_mismatch(sample: dict) -> Scenario:
    """The SCARA square (Table 2.2 truth) with a law built from a model drawn within ±``spread`` of
    every parameter (``seed``); optional ``sample_time`` [s], ``duration`` [s] and ``gain_scale``
    (multiplies the law's velocity gain, to provoke sampled-data instability).

    Keys: ``law`` in :data:`LAWS`, ``spread`` (relative, e.g. 0.5), ``seed`` (int).
    """
    law = sample.get("law", "pd")
    if law not in LAWS:
        raise ConfigError(f"law must be one of {LAWS}, got {law!r}")
    plant = thesis.scara2()
    spread = float(sample.get("spread", 0.0))
    model = plant.with_uncertainty(spread, seed=int(sample.get("seed", 0))) if spread > 0 else plant
    scale = float(sample.get("gain_scale", 1.0))
    if law == "pd":
        ctl = MotorPD(model, kp=100.0, kv=2.0 * scale)
    else:
        ctl = RigidComputedTorque(model, kp=900.0, kv=60.0 * scale, feedback="motor")
    settings = {"sample_time": float(sample.get("sample_time", 0.002))}
    if "duration" in sample:
        settings["duration"] = float(sample["duration"])
    return Scenario(f"square_mismatch[{law}]", plant, ctl, cartesian_square(profile="literal"), settings)
