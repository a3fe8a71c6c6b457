"""What every flexarm reference shares: vectorised sampling, the protocol call, peaks.

Convention of all references in this package: a reference is defined on ``[0, duration]``; before
``t = 0`` it holds its initial values and after ``t = duration`` its final values, with all derivatives
zero (every reference starts and ends at rest). Where a derivative jumps (e.g. the jerk of the literal
square of 5.7 at its corners) the value of the *following* piece is returned, except at
``t = duration`` where the last piece is used.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from flexarm.signals import ReferenceSample

from ._checks import finite_array

#: Keys of :meth:`TrajectoryReference.sample`: q1d and its time derivatives 1..4.
DERIVATIVE_KEYS = ("q", "dq", "ddq", "d3q", "d4q")


class TrajectoryReference(ABC):
    """Base of the references in :mod:`flexarm.trajectories` (implements :class:`flexarm.signals.Reference`).

    Subclasses set ``n`` (number of joints) and ``duration`` [s] and implement :meth:`sample`.
    """

    n: int
    duration: float

    @abstractmethod
    def sample(self, ts) -> dict[str, np.ndarray]:
        """Desired motion at the times ``ts`` [s], shape (T,).

        Returns a dict with ``q``, ``dq``, ``ddq``, ``d3q``, ``d4q``, each of shape (T, n) [rad, rad/s, ...
        rad/s⁴], and, for references defined in Cartesian space, ``x`` of shape (T, 3) [m].
        """

    def __call__(self, t: float) -> ReferenceSample:
        """The desired motion at one instant ``t`` [s]."""
        row = self.sample(np.array([t], dtype=float))
        return ReferenceSample(t=float(t), **{key: value[0] for key, value in row.items()})

    def peak(self, k: int, num: int = 20001) -> np.ndarray:
        """max |d^k q1d / dt^k| per joint over ``num`` equally spaced times in [0, duration], shape (n,)."""
        return np.max(np.abs(self.sample(np.linspace(0.0, self.duration, num))[DERIVATIVE_KEYS[k]]), axis=0)


def sample_times(ts) -> np.ndarray:
    """``ts`` as a finite (T,) float array (a scalar becomes shape (1,))."""
    return finite_array("ts", np.atleast_1d(ts), (None,))
