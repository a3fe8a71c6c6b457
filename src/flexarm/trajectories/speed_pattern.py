"""The speed pattern of thesis section 3.5 (one-link experiments, Fig. 3.1).

The thesis prints the acceleration phase as ``q̈1d = -140 t³(t - T)³ / T0³, 0 ≤ t ≤ T0`` with T0 = 0.08 s.
As printed it has no amplitude, writes T for T0 and is off by a factor 1/T0⁴ (it equals
140 T0³ τ³(1-τ)³). The intended shape, used here, is

    q̈1d(t) = 140 (V/T0) τ³ (1 - τ)³,   τ = t/T0,   0 ≤ t ≤ T0,

whose integral is the septic smoothstep: q̇1d rises from 0 to exactly V at t = T0 with zero acceleration,
jerk and snap at both ends (q1d is C⁴), covering V·T0/2 during the acceleration.
"""

from __future__ import annotations

import numpy as np

from . import _checks
from .polynomial import PolynomialReference, Segment, accel_cruise_decel, chain

#: Degree of the velocity polynomial of the 3.5 pattern (its derivative is 140 τ³(1-τ)³).
VELOCITY_ORDER = 7


class SpeedPattern(PolynomialReference):
    """Repeated moves with the speed pattern of section 3.5, for n joints at once.

    One move: accelerate for ``accel_time`` (q̈1d = 140 (V/T0) τ³(1-τ)³), cruise at V for ``cruise_time``,
    decelerate (mirror image of the acceleration), rest for ``dwell``. Each move displaces the joints by
    V·(T0 + cruise_time). Successive moves alternate direction (forward, back, forward, ...), so an even
    ``repetitions`` ends where it started; this is for watching an adaptive law learn over repeated motion.
    Holds ``start`` before t = 0 and the final position after ``duration``.

    Parameters
    ----------
    velocity : float or array (n,) [rad/s]
        Cruise velocity V of the first move (sign gives the direction; 0 keeps a joint still).
    cruise_time : float [s], >= 0
        Time at constant velocity V.
    accel_time : float [s], > 0, default 0.08
        T0 of the thesis: duration of the acceleration (and of the deceleration).
    dwell : float [s], >= 0
        Rest after each move.
    repetitions : int >= 1
        Number of moves.
    start : float or array (n,) [rad]
        Initial position.
    """

    def __init__(
        self,
        velocity,
        cruise_time: float,
        *,
        accel_time: float = 0.08,
        dwell: float = 0.0,
        repetitions: int = 1,
        start=0.0,
    ):
        n = max(np.size(velocity), np.size(start))
        self.velocity = _checks.vector("velocity", velocity, n)
        self.start = _checks.vector("start", start, n)
        self.cruise_time = _checks.positive("cruise_time", cruise_time, allow_zero=True)
        self.accel_time = _checks.positive("accel_time", accel_time)
        self.dwell = _checks.positive("dwell", dwell, allow_zero=True)
        self.repetitions = _checks.count("repetitions", repetitions)
        segments = []
        for k in range(self.repetitions):
            gain = (-1.0) ** k * self.velocity * self.accel_time
            segments += accel_cruise_decel(gain, self.accel_time, self.cruise_time, VELOCITY_ORDER)
            segments.append(Segment.rest(self.dwell, n))
        super().__init__(chain(self.start, segments))

    @property
    def move_time(self) -> float:
        """Duration of one move including its dwell, 2·T0 + cruise_time + dwell [s]."""
        return 2.0 * self.accel_time + self.cruise_time + self.dwell
