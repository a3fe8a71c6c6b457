"""Piecewise-polynomial references: rest-to-rest joint moves through waypoints.

Every move here is a chain of *segments* ``x(t_i + τ T_i) = x_i + g_i · P_i(τ)``, τ ∈ [0, 1], with a
normalised shape ``P_i`` (``P_i(0) = 0``), a gain vector ``g_i`` and the offset ``x_i`` accumulated from the
previous segments, so the position is continuous by construction. The chain is stored as a
:class:`scipy.interpolate.PPoly`, whose derivatives are exact (analytic) polynomials.

The rest-to-rest shapes are the *smoothsteps* ``S`` of odd degree ``2m + 1``: ``S(0) = 0``, ``S(1) = 1`` and
derivatives 1..m zero at both ends, i.e. ``S'(τ) = τ^m (1 - τ)^m / B(m+1, m+1)``:

==========  ==========================================  ======================  ====================
order       S(τ)                                         zero at both ends       peak S' (τ = 1/2)
==========  ==========================================  ======================  ====================
5 quintic   10τ³ - 15τ⁴ + 6τ⁵                            velocity, acceleration  15/8   = 1.875
7 septic    35τ⁴ - 84τ⁵ + 70τ⁶ - 20τ⁷                    ... + jerk              35/16  = 2.1875
9 nonic     126τ⁵ - 420τ⁶ + 540τ⁷ - 315τ⁸ + 70τ⁹        ... + snap              315/128 = 2.4609
==========  ==========================================  ======================  ====================

The septic smoothstep is also the *velocity* shape of the speed pattern of section 3.5, whose
acceleration is ``S'`` = 140 τ³(1-τ)³ (see :mod:`flexarm.trajectories.speed_pattern`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial
from scipy.interpolate import PPoly

from flexarm.errors import ConfigError

from . import _checks
from .base import DERIVATIVE_KEYS, TrajectoryReference, sample_times

#: Orders of the rest-to-rest polynomials (degree of q1d(t) on one segment).
REST_TO_REST_ORDERS = (5, 7, 9)

_TAU = Polynomial([0.0, 1.0])


def smoothstep(order: int) -> Polynomial:
    """The smoothstep S(τ) of odd degree ``order`` = 2m + 1 (3, 5, 7, 9): S(0) = 0, S(1) = 1,
    d^k S/dτ^k = 0 at τ = 0 and τ = 1 for k = 1..m."""
    m = (order - 1) // 2
    s = (_TAU**m * (1.0 - _TAU) ** m).integ()
    return s / s(1.0)


@dataclass(frozen=True)
class Segment:
    """One piece of a chain: ``x(t_i + τ·duration) = x_i + gain·shape(τ)``, τ ∈ [0, 1], ``shape(0) = 0``.

    duration [s]; gain (d,) in the units of x; shape: polynomial in the normalised time τ.
    """

    duration: float
    gain: np.ndarray
    shape: Polynomial

    @classmethod
    def rest(cls, duration: float, d: int) -> Segment:
        """``duration`` seconds at rest, in a d-dimensional chain."""
        return cls(duration, np.zeros(d), Polynomial([0.0]))


def chain(start: np.ndarray, segments: list[Segment]) -> PPoly:
    """The PPoly of the chain of ``segments`` starting at ``start`` (d,) at t = 0 (zero-length ones dropped).

    Coefficients in local time u = t - t_i: ``gain · a_j / T^j`` for the shape's τ^j coefficient a_j.
    """
    segments = [s for s in segments if s.duration > 0.0]
    degree = max(s.shape.degree() for s in segments)
    coeffs = np.zeros((degree + 1, len(segments), start.size))
    x = np.asarray(start, dtype=float)
    for i, seg in enumerate(segments):
        a = seg.shape.coef / seg.duration ** np.arange(seg.shape.coef.size)
        coeffs[degree - np.arange(a.size), i] = np.outer(a, seg.gain)
        coeffs[degree, i] += x
        x = x + seg.gain * seg.shape(1.0)
    breaks = np.concatenate([[0.0], np.cumsum([s.duration for s in segments])])
    return PPoly(coeffs, breaks)


def derivative_chain(p: PPoly, order: int = 4) -> list[PPoly]:
    """``[p, p', ..., p^(order)]`` as exact PPoly derivatives."""
    return [p] + [p.derivative(k) for k in range(1, order + 1)]


def held(ppolys: list[PPoly], ts: np.ndarray) -> np.ndarray:
    """Evaluate ``[p, p', p'', ...]`` at ``ts`` (T,), holding the end values outside the breakpoints.

    Returns shape (len(ppolys), T, d): ``p`` is clamped to its first/last value and every derivative is
    zero before the first and after the last breakpoint.
    """
    t0, t1 = ppolys[0].x[0], ppolys[0].x[-1]
    tc = np.clip(ts, t0, t1)
    values = np.stack([p(tc) for p in ppolys])
    values[1:, (ts < t0) | (ts > t1)] = 0.0
    return values


def waypoint_segments(
    waypoints: np.ndarray, durations: np.ndarray, dwell: np.ndarray, order: int
) -> list[Segment]:
    """Rest-to-rest smoothstep segments of ``order`` through ``waypoints`` (m+1, d), with ``durations``
    (m,) [s]; ``dwell[i]`` (m+1,) is a rest at waypoint i before leaving it (``dwell[m]``: after arriving)."""
    shape = smoothstep(order)
    d = waypoints.shape[1]
    segments = []
    for i, duration in enumerate(durations):
        segments += [Segment.rest(dwell[i], d), Segment(duration, waypoints[i + 1] - waypoints[i], shape)]
    return [*segments, Segment.rest(dwell[-1], d)]


def accel_cruise_decel(
    gain: np.ndarray, accel_time: float, cruise_time: float, velocity_order: int
) -> list[Segment]:
    """A rest-to-rest move by speed pattern: the velocity rises from 0 to V along the smoothstep of
    ``velocity_order`` in ``accel_time``, stays at V for ``cruise_time``, falls back mirrored.

    ``gain`` = V·accel_time (d,): the velocity is ``V·S(τ)`` and the position ``gain·∫₀^τ S``, so the
    acceleration phase covers gain/2 and the whole move gain·(1 + cruise_time/accel_time).
    """
    ramp = smoothstep(velocity_order).integ()
    return [
        Segment(accel_time, gain, ramp),
        Segment(cruise_time, gain * (cruise_time / accel_time), _TAU),
        Segment(accel_time, gain, _TAU - ramp),
    ]


class PolynomialReference(TrajectoryReference):
    """A reference whose q1d(t) is a PPoly with values (n,); optionally a Cartesian path x(t) (3,) [m].

    Derivatives 1..4 are the exact derivatives of the polynomial pieces. ``breakpoints`` (K,) [s] are the
    piece boundaries, where derivatives above the continuity order of the construction may jump.
    """

    def __init__(self, q: PPoly, x: PPoly | None = None):
        self._q = derivative_chain(q)
        self._x = x
        self.n = q.c.shape[2]
        self.duration = float(q.x[-1])
        self.breakpoints = q.x

    def sample(self, ts) -> dict[str, np.ndarray]:
        ts = sample_times(ts)
        out = dict(zip(DERIVATIVE_KEYS, held(self._q, ts), strict=True))
        if self._x is not None:
            out["x"] = held([self._x], ts)[0]
        return out


class JointMove(PolynomialReference):
    """Rest-to-rest moves through joint-space waypoints, each segment a smoothstep polynomial of ``order``.

    On segment i (duration T_i) ``q1d(t) = w_i + (w_{i+1} - w_i) S((t - t_i)/T_i)`` with S the smoothstep
    of :func:`smoothstep`: velocity and acceleration (order 5), and jerk (7), and snap (9) are zero at
    every waypoint, so the move is C², C³ or C⁴ across the joins (the first higher derivative jumps).
    Holds the first/last waypoint outside [0, duration].

    Parameters
    ----------
    waypoints : array (m+1, n) [rad]
        Joint positions, the first is the start.
    durations : float or array (m,) [s]
        Duration of each segment, > 0.
    dwell : float or array (m+1,) [s], default 0
        Rest at waypoint i before leaving it; ``dwell[m]`` is a final rest. A scalar applies to every
        waypoint (including an initial and a final rest).
    order : 5, 7 or 9
        Degree of the segment polynomials (quintic, septic, nonic).
    """

    def __init__(self, waypoints, durations, *, dwell=0.0, order: int = 5):
        waypoints = _checks.finite_array("waypoints", waypoints, (None, None))
        if waypoints.shape[0] < 2 or waypoints.shape[1] < 1:
            raise ConfigError(
                f"waypoints must have shape (m+1, n) with m >= 1, n >= 1, got shape {waypoints.shape}"
            )
        m = waypoints.shape[0] - 1
        self.order = _checks.choice("order", order, REST_TO_REST_ORDERS)
        self.waypoints = waypoints
        self.durations = _checks.durations("durations", durations, m)
        self.dwell = _checks.durations("dwell", dwell, m + 1, allow_zero=True)
        super().__init__(chain(waypoints[0], waypoint_segments(waypoints, self.durations, self.dwell, order)))


def rest_to_rest(q0, q1, duration: float, order: int = 5) -> JointMove:
    """Single rest-to-rest move from ``q0`` to ``q1`` ((n,) or scalar [rad]) in ``duration`` [s].

    ``order`` 5/7/9: quintic, septic, nonic (zero velocity, acceleration [, jerk [, snap]] at both ends).
    Peak velocity per joint: 1.875, 2.1875, 2.4609 × |q1 - q0| / duration at mid-move.
    """
    q0 = _checks.finite_array("q0", np.atleast_1d(q0), (None,))
    q1 = _checks.finite_array("q1", np.atleast_1d(q1), (q0.size,))
    return JointMove(np.stack([q0, q1]), [_checks.positive("duration", duration)], order=order)
