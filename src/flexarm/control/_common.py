"""Pieces every control law shares: the small base class, gain normalisation."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from flexarm.flexjoint.model import per_joint
from flexarm.signals import Measurement, ReferenceSample


def gain(value, model, name: str, *, positive: bool = True) -> np.ndarray:
    """A diagonal gain given as scalar, (n,) or diagonal (n, n) -> (n,), validated per joint."""
    return per_joint(value, model.n, name, model.arm.joint_names, positive=positive)


class Law:
    """Base class of flexarm's laws: a user law needs ``measures`` and ``__call__``; ``reset`` and
    ``internals`` default to no memory and nothing logged.

    >>> class MyPD(Law):
    ...     measures = frozenset({"q2", "v2"})
    ...     def __init__(self, kp, kv): self.kp, self.kv = kp, kv
    ...     def __call__(self, t, y, ref): return self.kp * (ref.q - y.q2) + self.kv * (ref.dq - y.v2)
    """

    measures: frozenset[str] = frozenset()

    def reset(self, t0: float, y: Measurement, ref: ReferenceSample) -> None:
        """Called once with the first measurement, before the first ``__call__``."""

    def __call__(self, t: float, y: Measurement, ref: ReferenceSample) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def internals(self) -> Mapping[str, np.ndarray]:
        """Signals to log each sample (estimates, Lyapunov function values, ...)."""
        return {}
