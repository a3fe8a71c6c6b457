"""What the simulator expects of a control law and of a state observer, written once.

This module is neutral, like :mod:`flexarm.signals`: the laws (:mod:`flexarm.control`), the observers
(:mod:`flexarm.observers`), the simulator (:mod:`flexarm.sim`) and the analyses (:mod:`flexarm.analysis`)
import it; it imports only :mod:`flexarm.signals`, :mod:`flexarm.errors` and numpy.

Two things live here:

* the duck-typing :class:`Controller` and :class:`Observer` Protocols (what any object must offer), and
* the base classes :class:`Law` and :class:`StateObserver`, which give every *optional* hook its default.

The per-sample data flow of :func:`flexarm.simulate` at t_k = k T (T the sample time [s]):

    plant state x(t_k) -> sensors -> observer.update(t_k, y_obs, u(k-1)) -> estimate
                                  -> law(t_k, y_law, ref(t_k)) -> u(k) -> saturation -> plant over [t_k, t_k+1)

Required
--------
``measures`` : frozenset of str
    The signals the object reads: a subset of :data:`flexarm.signals.SIGNALS` (``q1``, ``v1``, ``q2``,
    ``v2``, ``a2``); a law may also declare :data:`flexarm.signals.ESTIMATES` (``q1_hat``, ``v1_hat``),
    the estimate of the observer passed to ``simulate(observer=...)`` (declaring them without an observer is
    a ConfigError). Reading an undeclared signal raises :class:`~flexarm.signals.MeasurementError`.
``law(t, y, ref) -> u`` : (n,) motor torque at link level [N m]
    Called once per sample with the :class:`~flexarm.signals.Measurement` ``y`` and the
    :class:`~flexarm.signals.ReferenceSample` ``ref``. Both are **read-only**: writing into ``y.q1`` or
    ``ref.q`` raises ``ValueError`` (a law cannot move the plant or rewrite the reference).
``observer.update(t, y, u) -> Estimate``
    Called once per sample *before* the law, with the measurement of t_k and ``u`` = u(k-1), the torque
    held over [t_{k-1}, t_k) (zeros at the first sample). The estimate it returns is made from the
    measurements up to and including t_k and the torques up to u(k-1): the law of sample k may use it
    (declared as ``q1_hat``/``v1_hat``), no algebraic loop arises.

Optional hooks (defaults in :class:`Law` / :class:`StateObserver`)
------------------------------------------------------------------
``reset(t0, y, ref)`` (law) / ``reset()`` (observer)
    Called by the loop at the first sample of every run, before the first ``__call__``/``update``; a run
    never starts from a previous run's memory. Default: nothing.
``internals() -> {name: array}``
    Signals logged each sample (in ``Result.internals``). Default: nothing (the loop then skips logging).
``memory() -> (m,)`` and ``set_memory(z)``
    The object's memory between samples as one float vector, and its restoration: what
    :func:`flexarm.analysis.sampled_stability` perturbs. A memoryless object has neither (default: an empty
    vector and a no-op). ``set_memory(memory())`` must reproduce the next output bit for bit.
``max_sample_time`` : float [s]
    The slowest sample time the object can run at; ``simulate`` refuses a larger ``sample_time``.
    Default None (no limit).
``compiled() -> CompiledLaw or None`` (law)
    The law as one of the kernels the simulator's compiled loop runs (:class:`CompiledLaw`): with ideal
    sensors, no observer and no saturation a whole rollout is then one C call. The Python ``__call__``
    stays the definition; the kernel computes the same operations in the same order, bit for bit
    (tested). A law that logs runs compiled only when its kernel declares what it logs
    (``CompiledLaw.logs``, the names its ``internals`` returns: the kernel writes them each sample).
    Default None (the law runs in Python).
``batched(laws, t, y, ref) -> (B, n)`` (law class, a staticmethod)
    The law over B rollouts at once, for :func:`flexarm.sim.simulate_batch`'s lockstep loop (laws without a
    compiled kernel): ``laws`` the B laws (all of this class, declaring the same ``measures``), ``y`` one
    :class:`~flexarm.signals.Measurement` whose signals are read-only (B, n) arrays (row b: rollout b),
    ``ref`` the shared ReferenceSample. Row b of the result must equal ``laws[b](t, y_b, ref)`` bit for bit
    (elementwise arithmetic on stacked rows gives the same bits; a row-wise sum must keep its order) and
    leave each law's memory as that call would. Used from the second sample on (the first resets each law and
    calls it), only where the class that defines ``batched`` also defines ``__call__`` (a subclass that
    changes ``__call__`` runs one call per rollout) and the law logs nothing (:func:`batched_law`).
    Default None.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from flexarm.signals import Estimate, Measurement, ReferenceSample


@runtime_checkable
class Controller(Protocol):
    """A sampled control law (duck typing; :class:`Law` gives the optional hooks)."""

    measures: frozenset[str]

    def reset(self, t0: float, y: Measurement, ref: ReferenceSample) -> None:
        """Called at the first sample of every run, before the first call (the law's memory starts anew)."""

    def __call__(self, t: float, y: Measurement, ref: ReferenceSample) -> np.ndarray: ...


@runtime_checkable
class Observer(Protocol):
    """A state observer updated once per sample (duck typing; :class:`StateObserver` gives the hooks)."""

    measures: frozenset[str]

    def update(self, t: float, y: Measurement, u: np.ndarray) -> Estimate:
        """The estimate at ``t`` from the measurement ``y`` of ``t`` and the torque ``u`` held before it."""


@dataclass(frozen=True, eq=False)
class CompiledLaw:
    """A law written as one of the simulator's compiled kernels (what :meth:`Law.compiled` returns).

    Attributes
    ----------
    kernel : str
        ``"motor_pd"``: u = g1 (q1d - q2) + g2 (q̇1d - q̇2);
        ``"pd_gravity"``: u = ((g1 (q1d - q2) + g2 (q̇1d - q̇2)) + g3 G(q1d)) + g4 (∂G/∂q(q1d) q̇1d), the
        mat-vec summed column by column from the left;
        ``"computed_torque"``: a = (q̈1d - g2 (v - q̇1d)) - g1 (q - q1d), u = (RNEA(q, v, a) + g3 a) + g4 v;
        ``"rigid_hinf"``: the rigid chapter-6 law (6.2.12)/(6.3.12) + (6.2.19)/(6.3.19) of
        :class:`~flexarm.control.hinf.RigidHinf` on (q1, q̇1): ``matrices`` (K, Ge, Gv, J_add), ``gains`` (D,),
        ``options`` (1: M0, C0, G0 at the measured state, 0: along the reference,), logging s = ė + K e;
        ``"flexible_hinf"``: (6.4.3) + (6.4.6)/(6.4.13) of :class:`~flexarm.control.hinf.FlexibleHinf`:
        ``matrices`` (K, Ge, Gv), ``gains`` (Jm, Dm, Ks, D0, K_p, ρ̄_J, ρ̄_D, ρ̄_K, φ), ``options`` (feedback
        0 link / 1 motor, robust 0 none / 1 sign / 2 boundary, gravity 0 reference / 1 estimate), logging q2d,
        s_m, t_robust.
        G, RNEA, M0, C0 are the plant's own rigid-body model (the law must use the plant's parameters).
    gains : tuple of (n,) float arrays
        g1..g4 of the first three kernels (unused ones zero); the chapter-6 kernels' vectors.
    feedback : "motor" or "link"
        Whether (q, v) of ``computed_torque`` are the motor (q2, q̇2) or the link (q1, q̇1) signals.
    model : object
        The model whose rigid-body dynamics the kernel's G / RNEA must equal (the simulator runs the kernel
        only when it is the plant's own model, else the Python law).
    matrices : tuple of (n, n) float arrays
        The kernel's matrix gains (``rigid_hinf``: K, Ge = T22⁻¹R⁻¹T21, Gv = T22⁻¹R⁻¹T22, J_add).
    logs : tuple of str
        The signals the kernel logs each sample, (n,) each: exactly what the law's ``internals`` returns (a law
        that logs anything else runs in Python).
    options : tuple of int
        The chapter-6 kernels' structural choices (see ``kernel``).
    """

    kernel: str
    gains: tuple
    feedback: str = "motor"
    model: object = None
    matrices: tuple = ()
    logs: tuple = ()
    options: tuple = ()


class Law:
    """Base class of flexarm's laws: a user law needs ``measures`` and ``__call__``; the optional hooks
    (module docstring) default to no memory, nothing logged and no sample-time limit.

    >>> class MyPD(Law):
    ...     measures = frozenset({"q2", "v2"})
    ...     def __init__(self, kp, kv): self.kp, self.kv = kp, kv
    ...     def __call__(self, t, y, ref): return self.kp * (ref.q - y.q2) + self.kv * (ref.dq - y.v2)
    """

    measures: frozenset[str] = frozenset()
    #: Slowest sample time [s] the law can run at (None: no limit).
    max_sample_time: float | None = None

    def reset(self, t0: float, y: Measurement, ref: ReferenceSample) -> None:
        """Called once with the first measurement, before the first ``__call__``."""

    def __call__(self, t: float, y: Measurement, ref: ReferenceSample) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def internals(self) -> Mapping[str, np.ndarray]:
        """Signals to log each sample (estimates, Lyapunov function values, ...)."""
        return {}

    def memory(self) -> np.ndarray:
        """The law's memory between samples as one vector (empty: memoryless)."""
        return np.zeros(0)

    def set_memory(self, z) -> None:
        """Restore the memory returned by :meth:`memory`."""

    def compiled(self) -> CompiledLaw | None:
        """The law as a compiled kernel of the simulator, or None (run in Python)."""
        return None

    #: ``batched(laws, t, y, ref) -> (B, n)``, a staticmethod: the law over B rollouts at once (module
    #: docstring); None: one call per rollout.
    batched = None


class StateObserver:
    """Base class of state observers: a user observer needs ``measures`` and ``update``; ``reset`` and the
    memory hooks default to nothing (see the module docstring for the timing of ``update``).

    >>> class Passthrough(StateObserver):
    ...     measures = frozenset({"q1", "v1"})
    ...     def update(self, t, y, u): return Estimate(y.q1.copy(), y.v1.copy())
    """

    measures: frozenset[str] = frozenset()

    def reset(self) -> None:
        """Forget everything: the next ``update`` is the first of a run."""

    def update(self, t: float, y: Measurement, u: np.ndarray) -> Estimate:  # pragma: no cover
        """The estimate at t from the measurement ``y`` of t and ``u``, the torque held over the interval that
        ends at t (zeros at the first sample)."""
        raise NotImplementedError

    def memory(self) -> np.ndarray:
        """The observer's memory between samples as one vector (empty: memoryless)."""
        return np.zeros(0)

    def set_memory(self, z) -> None:
        """Restore the memory returned by :meth:`memory`."""


def logs_internals(controller) -> bool:
    """Whether a law logs anything: it defines ``internals`` other than :meth:`Law.internals`."""
    method = getattr(type(controller), "internals", None)
    return method is not None and method is not Law.internals


def _owner(cls: type, name: str) -> type | None:
    """The class of ``cls``'s MRO that defines ``name``."""
    return next((k for k in cls.__mro__ if name in k.__dict__), None)


def batched_law(controllers):
    """The ``batched`` hook (module docstring) that may run all of ``controllers`` at once, or None: every law
    of one class, which defines ``batched`` where it defines ``__call__`` (an inherited ``batched`` may not
    match a subclass's ``__call__``), declaring the same ``measures`` and logging nothing (internals are
    recorded per rollout and sample)."""
    controllers = list(controllers)
    if not controllers:
        return None
    cls = type(controllers[0])
    if any(type(c) is not cls for c in controllers) or getattr(cls, "batched", None) is None:
        return None
    if _owner(cls, "batched") is not _owner(cls, "__call__") or logs_internals(controllers[0]):
        return None
    if len({frozenset(c.measures) for c in controllers}) != 1:
        return None
    return cls.batched
