"""Signals exchanged between references, plants, controllers, observers and the runner.

This module is deliberately neutral: control laws, observers and the simulator all import it, and it
imports none of them. Conventions (thesis, section 2.2): ``q1`` link positions, ``q2`` equivalent motor
positions at link level (``q2 = q_m / G_r``), ``v1``/``v2`` their velocities, ``u`` motor torque at link
level. All vectors are float64 arrays of shape ``(n,)`` in SI units (rad, rad/s, N m).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

#: The signals a controller or observer may declare in ``measures``.
SIGNALS = frozenset({"q1", "v1", "q2", "v2", "a2"})


@dataclass(frozen=True)
class ReferenceSample:
    """Desired link motion at one instant.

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
        at dt = 0, which is all :func:`flexarm.control._common.derivatives_along` needs when a law
        differentiates its desired motor trajectory along the predicted motion."""
        if dt == 0.0:
            return self
        d1, d2, d3, d4 = dt, dt * dt / 2, dt**3 / 6, dt**4 / 24
        return ReferenceSample(
            self.t + dt,
            self.q + d1 * self.dq + d2 * self.ddq + d3 * self.d3q + d4 * self.d4q,
            self.dq + d1 * self.ddq + d2 * self.d3q + d3 * self.d4q,
            self.ddq + d1 * self.d3q + d2 * self.d4q,
            self.d3q + d1 * self.d4q,
            self.d4q,
            self.x,
        )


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
        if name in SIGNALS:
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


class Controller(Protocol):
    """A sampled control law. ``measures`` is the subset of :data:`SIGNALS` it reads."""

    measures: frozenset[str]

    def reset(self, t0: float, y: Measurement, ref: ReferenceSample) -> None: ...

    def __call__(self, t: float, y: Measurement, ref: ReferenceSample) -> np.ndarray: ...

    def internals(self) -> Mapping[str, np.ndarray]: ...


class Observer(Protocol):
    """A state observer updated once per sample from measurements and the applied torque."""

    measures: frozenset[str]

    def update(self, t: float, y: Measurement, u: np.ndarray) -> Estimate: ...
