"""Pieces every control law shares: the small base class, gain normalisation, the desired motor
trajectory synthesis (q2d from a link torque demand) with its derivatives, analytic (along the
model-predicted link motion) or digital (backward differences)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexarm._ordered import dot_cols as dot_cols  # re-exported: neutral, the observers use them too
from flexarm._ordered import dot_rows as dot_rows
from flexarm._ordered import finite_sum as finite_sum
from flexarm._ordered import vdot as vdot
from flexarm.control import _native_laws
from flexarm.errors import ConfigError
from flexarm.protocols import Law
from flexarm.signals import ReferenceSample
from flexarm.validation import check_choice, check_sample_time, per_joint

#: How a law obtains the derivatives of its desired motor trajectory: backward differences at the sample
#: rate (what the thesis did) or analytically along the model-predicted link motion.
DERIVATIVE_MODES = ("digital", "analytic")


def check_mode(derivatives: str) -> str:
    """``derivatives`` in :data:`DERIVATIVE_MODES`, or ConfigError."""
    return check_choice("derivatives", derivatives, DERIVATIVE_MODES)


def check_same_arm(model, other, label: str) -> None:
    """``other`` (a model, or None) has the same joints as ``model``, or ConfigError naming ``label``."""
    if other is None:
        return
    if other.n != model.n or tuple(other.arm.joint_names) != tuple(model.arm.joint_names):
        raise ConfigError(f"{label} must have the same joints as model ({list(model.arm.joint_names)}), "
                          f"got {list(other.arm.joint_names)}")


def gain(value, model, name: str, *, positive: bool = True) -> np.ndarray:
    """A diagonal gain given as scalar, (n,) or diagonal (n, n) -> (n,), validated per joint."""
    return per_joint(value, model.n, name, model.arm.joint_names, positive=positive)


_UNDECIDED = object()


def native_frame(law, kernel, step: str) -> _native_laws.Frame:
    """``law``'s own frame of the compiled ``step`` (made on first use, again for another kernel, and for a copy
    of the law at its first call: the frame holds the law's outputs, which two laws must not share)."""
    f = law.__dict__.get("_frames")
    if f is None or f[0] is not kernel or f[2] != id(law):  # (a copy carries its original's id: it cannot be its own)
        f = law._frames = (kernel, _native_laws.Frame(kernel.input_sizes[step], kernel.output_sizes[step]), id(law))
    return f[1]


def without_kernel(state: dict) -> dict:
    """A law's ``__dict__`` for pickling: without its compiled kernel and input frame (addresses)."""
    state = state.copy()
    state.pop("_compiled", None)
    state.pop("_frames", None)
    return state


class LinkMotorLaw(Law):
    """Set-up shared by the laws of chapters 3-4, which measure links and motors and use
    e = q_d - q, q̇r = q̇d + Λe, s = q̇r - q̇ with one Λ for links and motors (3.2.2)/(4.2.3).

    ``jet_model`` is the model whose predicted link motion gives the analytic q̇2d, q̈2d (default: the
    law's model); ``truth``, if given, is used only to evaluate the logged Lyapunov function.
    """

    measures = frozenset({"q1", "v1", "q2", "v2"})

    def _setup(self, model, *, sample_time, lam, kd1, kd2, derivatives, jet_model, truth) -> None:
        self.model = model
        self.T = check_sample_time(sample_time)
        self.lam = gain(lam, model, "lam")
        self.kd1 = gain(kd1, model, "kd1")
        self.kd2 = gain(kd2, model, "kd2")
        self.mode = check_mode(derivatives)
        check_same_arm(model, jet_model, "jet_model")
        check_same_arm(model, truth, "truth")
        self.jet_model = model if jet_model is None else jet_model
        self.truth = model if truth is None else truth
        self.t_prev: float | None = None

    def _kernel(self):
        """The compiled analytic step (``flexarm.control._native_laws``) or None for the Python path (the
        digital mode, ``native=False``, ``FLEXARM_NATIVE=0``, no library, continuous joints); decided once per
        law object after each ``reset`` (copies share it, pickles leave it behind)."""
        k = self.__dict__.get("_compiled", _UNDECIDED)
        if k is _UNDECIDED:
            k = None
            if getattr(self, "native", False) and self.mode == "analytic":
                k = _native_laws.kernel(self.model, self.jet_model)
            self._compiled = k
        return k

    def __getstate__(self):
        """Pickles leave the compiled kernel behind (the unpickled law finds its own when it runs)."""
        return without_kernel(self.__dict__)

    def _check_time(self, t: float) -> None:
        """The law integrates its own states at ``sample_time``: refuse to be called at another rate."""
        if self.t_prev is not None:
            dt = t - self.t_prev
            if dt > 0 and abs(dt - self.T) > 1e-6 * self.T:
                raise ConfigError(f"{type(self).__name__} was built for sample_time = {self.T} s but is called "
                                  f"every {dt:.6g} s: pass the simulator's sample_time")
        self.t_prev = t


# ----------------------------------------------------------------------------- desired motor trajectory
@dataclass(frozen=True)
class MotorTrajectory:
    """Desired equivalent motor position q2d and its first two derivatives, each (n,)."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray


def desired_motor_trajectory(ref: ReferenceSample, tau, dtau, ddtau, Ks, dKs=0.0, ddKs=0.0) -> MotorTrajectory:
    """q2d = q1d + K̂s⁻¹ τ and its derivatives by the quotient rule (time-varying K̂s allowed).

    τ is the torque the springs must deliver to the links beyond Ks q1d: (3.3.9) τ = Ỹ_d1 P̃ + K_D1 s1,
    (4.3.13) τ = Y_d1 (P̄1 + U_p1) + K_D1 s1, (5.3.1)/(5.4.8) θd - Ks q1d = Y_d P - K_2 s_q
    (θd = Ks q2d), (6.4.3) likewise. With w = τ / K̂s:
        ẇ = (τ̇ - w K̂̇s) / K̂s,   ẅ = (τ̈ - 2 ẇ K̂̇s - w K̂̈s) / K̂s.
    """
    w = tau / Ks
    dw = (dtau - w * dKs) / Ks
    ddw = (ddtau - 2.0 * dw * dKs - w * ddKs) / Ks
    return MotorTrajectory(ref.q + w, ref.dq + dw, ref.ddq + ddw)


def link_jet(model, q1, v1, q2, v2, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Model-predicted link acceleration q̈1 and jerk q⃛1 from (2.2.5), given q1, q̇1, q2, q̇2.

    q̈1 = ABA(q1, q̇1, Ks (q2 - q1)) with the model's D; q⃛1 = ∂q̈1/∂q1 q̇1 + ∂q̈1/∂q̇1 q̈1 + ∂q̈1/∂q2 q̇2,
    the directional derivative taken by a central difference of step h [s] along (q̇1, q̈1, q̇2).
    """
    arm, Ks, D = model.arm, model.stiffness, model.link_damping

    def acc(a, b, c):
        return arm.forward_dynamics(a, b, Ks * (c - a), damping=D)

    a1 = acc(q1, v1, q2)
    j1 = (acc(q1 + h * v1, v1 + h * a1, q2 + h * v2) - acc(q1 - h * v1, v1 - h * a1, q2 - h * v2)) / (2 * h)
    return a1, j1


def derivatives_along(fn, q1, v1, a1, j1, h: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f, ḟ, f̈) of ``f = fn(τ, q1(τ), q̇1(τ))`` at τ = 0, along the predicted link motion.

    q1(τ) = q1 + τ q̇1 + τ²/2 q̈1 + τ³/6 q⃛1 and q̇1(τ) = q̇1 + τ q̈1 + τ²/2 q⃛1 (the chain rule with the
    model-predicted acceleration and jerk, A3.2); ``fn`` receives the time offset τ [s] so that it can
    advance the reference (and estimates) too. Central differences of step h: the truncation of the
    predicted path is odd in τ and cancels, so both derivatives are O(h²) accurate.
    """
    def at(tau):
        return fn(tau, q1 + tau * v1 + tau**2 / 2 * a1 + tau**3 / 6 * j1, v1 + tau * a1 + tau**2 / 2 * j1)

    f0, fp, fm = at(0.0), at(h), at(-h)
    return f0, (fp - fm) / (2 * h), (fp - 2 * f0 + fm) / h**2


def link_regressor(model, q1, v1, a, v_ref) -> np.ndarray:
    """Y_1 (n, r + n) of :meth:`FlexibleJointArm.link_regressor`, Y_1 [π_b; D] = M a + C(q1, q̇1) v_ref + G + D v_ref,
    in two Pinocchio regressor passes instead of three (:meth:`RigidArm.velocity_regressor`):
    Y_b = [Y(q1, w, a) - Y0(q1, z)] on the base columns, w = (q̇1 + v_ref)/2, z = (q̇1 - v_ref)/2 (equal to the
    three-pass form to round-off; the compiled law steps do the same passes)."""
    arm = model.arm
    Y = arm.regressor(q1, (v1 + v_ref) * 0.5, a) - arm.velocity_regressor(q1, (v1 - v_ref) * 0.5)
    return np.hstack([Y[:, arm.base_parameters().columns], np.diag(v_ref)])


def shift(ref: ReferenceSample, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q1d, q̇1d, q̈1d) at t + dt [rad, rad/s, rad/s²], each (n,), by the 4th-order Taylor expansion of
    :meth:`ReferenceSample.shifted` summed term by term, left to right (the order the compiled law kernels
    use; ``shifted`` multiplies by a matrix, whose summation order is BLAS's). ``dt == 0`` returns the rows."""
    if dt == 0.0:
        return ref.q, ref.dq, ref.ddq
    c1, c2, c3, c4 = dt, dt**2 / 2, dt**3 / 6, dt**4 / 24
    return (((ref.q + c1 * ref.dq) + c2 * ref.ddq) + c3 * ref.d3q) + c4 * ref.d4q, \
        ((ref.dq + c1 * ref.ddq) + c2 * ref.d3q) + c3 * ref.d4q, \
        (ref.ddq + c1 * ref.d3q) + c2 * ref.d4q


class BackwardDifference:
    """Digital differentiation at the sample rate, ẋ(k) ≈ (x(k) - x(k-1)) / T (what the thesis did
    for q̇2d and q̈2d, section 3.5). Zero at the first sample. Exposes ``memory()``/``set_memory()`` for
    the sampled-data stability check."""

    def __init__(self, sample_time: float, n: int):
        self.T, self.n = float(sample_time), n
        self.prev: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        d = np.zeros(self.n) if self.prev is None else (x - self.prev) / self.T
        self.prev = np.array(x, dtype=float)
        return d

    def memory(self) -> np.ndarray:
        return np.zeros(self.n) if self.prev is None else self.prev

    def set_memory(self, z) -> None:
        self.prev = np.array(z, dtype=float)
