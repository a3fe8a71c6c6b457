"""Signals exchanged between references, plants, controllers, observers and the runner.

This module is deliberately neutral: control laws, observers and the simulator all import it, and it
imports none of them (what a law or an observer must offer is in :mod:`flexarm.protocols`).
Conventions (thesis, section 2.2): ``q1`` link positions, ``q2`` equivalent motor
positions at link level (``q2 = q_m / G_r``), ``v1``/``v2`` their velocities, ``u`` motor torque at link
level. All vectors are float64 arrays of shape ``(n,)`` in SI units (rad, rad/s, N m).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

#: The sensor signals a controller or observer may declare in ``measures``.
SIGNALS = frozenset({"q1", "v1", "q2", "v2", "a2"})
#: The estimates of the observer run by ``simulate(observer=...)`` that a law may also declare in ``measures``:
#: ``q1_hat``, ``v1_hat`` = ``Estimate.q1``, ``Estimate.v1`` of that sample (see :mod:`flexarm.protocols`).
ESTIMATES = frozenset({"q1_hat", "v1_hat"})
#: Everything a law may declare.
LAW_SIGNALS = SIGNALS | ESTIMATES


class ReferenceSample(NamedTuple):
    """Desired link motion at one instant (immutable; a named tuple, so the simulator builds one per
    sample from its tabulated rows at the cost of a tuple).

    Attributes
    ----------
    t : float
        Time [s].
    q, dq, ddq, d3q, d4q : ndarray, shape (n,)
        Desired link position q1d [rad] and its first four time derivatives
        [rad/s, rad/s², rad/s³, rad/s⁴] (assumption A3.2 asks for four).
    x : ndarray, shape (3,), optional
        Desired end-point position [m] when the reference was defined in Cartesian space.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    d3q: np.ndarray
    d4q: np.ndarray
    x: np.ndarray | None = None

    def derivative(self, k: int) -> np.ndarray:
        """The k-th time derivative of q1d, k = 0..4."""
        return (self.q, self.dq, self.ddq, self.d3q, self.d4q)[k]

    def shifted(self, dt: float) -> ReferenceSample:
        """The reference at t + dt by its 4th-order Taylor expansion: exact in every derivative up to q1d⁽⁴⁾
        at dt = 0, which is all ``flexarm.control._common.derivatives_along`` needs when a law
        differentiates its desired motor trajectory along the predicted motion."""
        if dt == 0.0:
            return self
        rows = _taylor(float(dt)) @ np.stack(self[1:6])  # (q, q̇, q̈, q⁽³⁾, q⁽⁴⁾) at t + dt
        return ReferenceSample(self.t + dt, *rows, self.x)


@functools.lru_cache(maxsize=64)
def _taylor(dt: float) -> np.ndarray:
    """The (5, 5) map of (q, q̇, q̈, q⁽³⁾, q⁽⁴⁾) at t to their 4th-order Taylor values at t + dt:
    entry (i, j) = dt^(j-i) / (j-i)! for j >= i (laws shift by the same few dt every sample)."""
    T = np.zeros((5, 5))
    for i in range(5):
        for j in range(i, 5):
            T[i, j] = dt ** (j - i) / math.factorial(j - i)
    T.flags.writeable = False
    return T


@runtime_checkable
class Reference(Protocol):
    """A desired link trajectory: ``ref(t)`` gives a :class:`ReferenceSample`."""

    n: int
    duration: float

    def __call__(self, t: float) -> ReferenceSample: ...


@dataclass
class Measurement:
    """What the sensors deliver at one sample, restricted to what the reader declared.

    Reading a signal that is not part of the measurement raises :class:`MeasurementError`, so a
    motor-only law provably never sees a link state.
    """

    t: float
    values: dict[str, np.ndarray]
    source: str = "controller"

    def __getattr__(self, name: str) -> np.ndarray:
        if name in LAW_SIGNALS:
            try:
                return self.values[name]
            except KeyError:
                raise MeasurementError(
                    f"{self.source} read signal {name!r}, which it does not declare in `measures` "
                    f"(it measures only {sorted(self.values)})"
                ) from None
        raise AttributeError(name)


class MeasurementError(RuntimeError):
    """A controller or observer read a signal it did not declare."""


@dataclass
class Estimate:
    """State estimate of an observer: link position/velocity (and optionally more)."""

    q1: np.ndarray
    v1: np.ndarray
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)
