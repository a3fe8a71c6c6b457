"""Sampled-data stability: the spectral radius of the linearised one-period closed-loop map.

The thesis's theorems are continuous-time; a law is sampled at T with a zero-order hold and its
measurements are differentiated and filtered at the same rate. Whether that loop is stable is
decided by the one-period map z_k -> z_{k+1} of the *whole* loop (plant state, sensor memory,
controller memory, observer memory). :func:`sampled_stability` linearises that map by central finite
differences **through the same code the simulator runs** (:meth:`flexarm.sim.loop.ClosedLoop.period`:
measure, decide, advance) at a sample of the reference, and returns its eigenvalues: |λ|max < 1 means
locally stable there.

Components with memory (sensor chains, adaptive laws, observers) expose it as ``memory() -> (m,)`` and
``set_memory(z)`` (:mod:`flexarm.protocols`); memoryless laws need nothing. Sensor noise is switched off
for the linearisation.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flexarm.errors import ConfigError, DivergenceError
from flexarm.flexjoint.rigid_plant import as_plant
from flexarm.sim.loop import ClosedLoop
from flexarm.sim.sensors import Sensors


@dataclass(frozen=True)
class SampledStability:
    """Result of :func:`sampled_stability`."""

    spectral_radius: float
    eigenvalues: np.ndarray
    t: float
    sample_time: float
    dimension: int
    substeps: int

    @property
    def stable(self) -> bool:
        """True when the sampled-data loop is asymptotically stable: ``spectral_radius`` < 1."""
        return self.spectral_radius < 1.0

    def __str__(self) -> str:
        verdict = "stable" if self.stable else "UNSTABLE"
        return (f"sampled-data loop at t = {self.t:.4g} s, T = {1e3 * self.sample_time:.4g} ms: spectral radius "
                f"{self.spectral_radius:.6f} ({verdict}; {self.dimension} states)")


def sampled_stability(plant, controller, reference, *, sample_time: float, t: float = 0.0, sensors=None,
                      disturbances=(), observer=None, substeps=None, x0=None, eps: float = 1e-6) -> SampledStability:
    """Spectral radius of the one-period closed-loop map at the sample nearest to ``t``.

    The loop is first run from the start of the reference to that sample (same initial state as
    :func:`flexarm.simulate`), then every component of z = (x, memory) is perturbed by ±eps·max(1, |z_i|).
    The controller and observer passed in are used (and left in the state reached); pass fresh ones.
    """
    plant = as_plant(plant)  # a RigidArm is checked as RigidPlant(arm)
    sensors = dataclasses.replace(sensors or Sensors(), noise={})
    loop = ClosedLoop(plant, controller, reference, sample_time=sample_time, sensors=sensors,
                      disturbances=disturbances, observer=observer, substeps=substeps)
    n, T = plant.n, loop.T
    k_star = max(1, round(t / T))  # at least one sample first, so the memories are initialised
    if k_star * T > reference.duration + 1e-9:
        raise ConfigError(f"t = {t} s lies beyond the reference ({reference.duration} s)")
    r0 = reference(0.0)
    x = plant.state(r0.q, r0.dq, None, r0.dq) if x0 is None else np.array(x0, dtype=float)
    for k in range(k_star):
        x = loop.period(k, x)
        if not np.all(np.isfinite(x)) or np.abs(x).max() > 1e6:
            raise DivergenceError(f"the loop diverged at t = {(k + 1) * T:.4f} s, before the linearisation point "
                                  f"t = {k_star * T:.4f} s: choose an earlier t", time=(k + 1) * T)
    mem0 = loop.memory()
    z0 = np.concatenate([x, mem0])

    def one_period(z: np.ndarray) -> np.ndarray:
        loop.set_memory(z[4 * n:])
        return np.concatenate([loop.period(k_star, z[:4 * n]), loop.memory()])

    J = np.empty((z0.size, z0.size))
    for i in range(z0.size):
        h = eps * max(1.0, abs(z0[i]))
        zp, zm = z0.copy(), z0.copy()
        zp[i] += h
        zm[i] -= h
        J[:, i] = (one_period(zp) - one_period(zm)) / (2 * h)
    loop.set_memory(mem0)
    lam = np.linalg.eigvals(J)
    return SampledStability(float(np.abs(lam).max()), lam, k_star * T, T, z0.size, loop.substeps)
