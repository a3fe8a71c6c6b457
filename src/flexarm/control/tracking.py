"""Nonlinear tracking control of flexible-joint arms through a "desired fictional motor position" (thesis ch. 5).

Notation (5.2.1)-(5.2.3), chapter 5's sign convention (kept here; chapters 3-4 use the opposite one):

    θ = Ks q2,   e_q = q1 - q1d,   q̇r = q̇1d - K1 e_q,   s_q = q̇1 - q̇r,
    e_θ = θ - θd,   q̇rθ = θ̇d - K1 e_θ,   s_θ = θ̇ - q̇rθ,   e_kθ = Ks⁻¹ e_θ = q2 - Ks⁻¹θd,
    Y_d P = M(q1) q̈r + C(q1, q̇1) q̇r + G(q1) + D q̇r                                           (5.2.3)

with P = P1 = [π_b; D] the link parameters (``model.link_regressor(..., drop_zero=True)``: for the SCARA
π_b = (ZZ1R, MX2, ZZ2) = (P1, P3/l1, P2) of 5.7).

=============================  ==================================  ===============  ================
law                            equations                           measures         observer
=============================  ==================================  ===============  ================
``FullStateTracking``          θd (5.3.1), u (5.3.5), V (5.3.7)    q1, v1, q2, v2   none
``ObserverTracking``           θd (5.4.8), u (5.4.14), V (5.4.18)  q2, v2, a2       SlidingObserver
``AdaptiveObserverTracking``   θd (5.5.9), P̂ (5.5.10), u (5.4.14)  q2, v2, a2       RobustSliding…
=============================  ==================================  ===============  ================

Departures from the print (each re-derived; see THESIS_NOTES.md):

* (5.4.8): s'_q = (q̇1d - x̂2) + K1(q1d - q̂1) as printed is -ŝ_q and gives positive feedback; the form
  consistent with (5.4.9)-(5.4.11) is ŝ_q = x̂2 - q̇r(x̂1), q̇r(x̂1) = q̇1d - K1(x̂1 - q1d), used here.
* (5.3.4): "substitution of θ = θd - e_θ" contradicts e_θ = θ - θd of (5.2.2); (5.3.4) itself is right
  for θ = θd + e_θ, which is what is used.
* (5.5.12) prints "+ Y_d e_p" with e_p = P - P̂; with θd = Y_d P̂ + ... it is "- Y_d e_p", and then the
  printed adaptation law (5.5.10) P̂̇ = -M_p⁻¹ Y_dᵀ s_q is exactly the one that cancels it in V̇ (checked).
  s_q is not measurable: the observer's ŝ_q is used (as θd does).
* "choose u in (5.4.5)" means (5.2.5); "(4.5.11)" means (5.5.11).
* (5.4.14) cancels the motor inertia with the *measured* θ̈ = Ks q̈2c. With q̈2c the backward difference
  of the sampled motor velocity this is unstable at any sample time: the inertia cancellation turns the
  motor loop into Jm (T/2) s³ + 0·s² + (Dm + K4) s + (Ks + K3) (no s² term: two roots in the right
  half plane, growth ≈ (Ks + K3) / (2 (Dm + K4)) 1/s), and at T = 2 ms with K4 = Ks the velocity loop
  alone (ε = T K4/Jm ≈ 100) diverges within a few samples. ``acceleration_feedback`` κ (default 1:
  the print) cancels κ Jm with the measurement and feeds (1 - κ) Jm Ks⁻¹θ̈d forward instead; κ = 0 is
  the feedforward form of (5.3.5). The continuous error dynamics become
  (1 - κ) Jm ë_kθ + (Dm + K4) ė_kθ + (Ks + K3) e_kθ = Ks e_q, equal to (5.4.15) for κ = 1.

θ̇d, θ̈d are computed either digitally (``derivatives="digital"``: backward differences at the sample
rate, what the thesis did) or analytically (``"analytic"``: the chain rule along the model-predicted link
motion from the *estimated* link state, Remark 5.4.2: the link jet q̈1, q⃛1 at (x̂1, x̂2, q2, q̇2) by the
model (the formulas of :func:`~flexarm.control._common.link_jet`) and central differences of θd along it
(those of :func:`~flexarm.control._common.derivatives_along`, the reference advanced by its 4th-order
Taylor expansion as in :meth:`ReferenceSample.shifted <flexarm.signals.ReferenceSample.shifted>`), written
out here elementwise in a fixed order.

Compiled kernel (``native``, default: when :func:`flexarm.native.enabled`): θd, θ̇d, θ̈d and M̂(q1) of
the analytic mode (and Y_d of the adaptive law) run in C++ (:class:`flexarm.observers._native.LinksTwin`),
the same arithmetic in the same order as the Python path, which stays the reference (bitwise identical:
central differences of step 1e-4 s amplify any round-off difference of θd by 1e8 in θ̈d, so nothing less
would do). Hence no matrix-vector product in θd (a BLAS product's summation order cannot be reproduced):
M q̈r + C(q1, q̇1) q̇r + G is two RNEA passes (:meth:`LinkModel.slotine_li
<flexarm.observers.LinkModel.slotine_li>`). The adaptive law uses the kernel when it does not differentiate
its estimate (P̂̇ = 0 along the path, the default structure): θd = Y_d P̂ + ... is then evaluated as
M̂ q̈r + Ĉ q̇r + Ĝ + D̂ q̇r at the realised P̂ (the same value to round-off), and Y_d is formed once per sample,
for (5.5.10) only. The step of (5.5.10) itself (Y_dᵀ ŝ, Bᵀ(·), the clip, P̂ = B σ̂ and the realisation of the
next P̂'s inertias) runs in the same compiled call when the observer keeps its own parameters and no
``min_inertia`` shortening applies (:meth:`AdaptiveObserverTracking.step_compiled`; the default construction),
its products summed left to right on both paths (``flexarm._ordered``).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import ClassVar

import numpy as np

from flexarm import native
from flexarm.control._common import (
    BackwardDifference,
    Law,
    check_mode,
    check_sample_time,
    dot_cols,
    dot_rows,
    gain,
)
from flexarm.control.tracking_design import tracking_design
from flexarm.errors import ConfigError
from flexarm.observers import _native
from flexarm.observers.robust_sliding import RobustBounds, RobustSlidingObserver, parameter_box, robust_bounds
from flexarm.observers.sliding import LinkModel, SlidingObserver
from flexarm.signals import ReferenceSample

#: Gains of thesis 5.7 (K3, K4 as multiples of Ks).
THESIS_GAINS = {"K1": 1.0, "K2": 50.0, "K3_over_Ks": 5.0, "K4_over_Ks": 1.0}
#: Observer gains of thesis 5.7.
THESIS_OBSERVER = {"Q": 30.0, "lambda1": (0.01, 0.1), "gamma1": 200.0, "gamma2": 100.0}
#: The adaptive default's Λ1 is at least this many times the velocity error its observer's model error
#: forces on the sliding surface (:func:`mismatch_velocity`).
LAMBDA1_MARGIN = 2.0


def thesis_observer_gains(model, given=None) -> dict:
    """The sliding observer gains of thesis 5.7 as :class:`~flexarm.observers.SlidingObserver` keywords.

    Parameters
    ----------
    model : FlexibleJointArm
        Only its joint count is used: Λ1 = (0.01, 0.1) [rad/s] on the 2-joint SCARA, 0.05 per joint otherwise.
    given : dict, optional
        Keywords that override the thesis values (``Q`` [N m s/rad], ``lambda1`` [rad/s], ``gamma1`` [1/s],
        ``gamma2`` [1/s²]).

    Returns
    -------
    dict
        ``{"Q": 30, "lambda1": ..., "gamma1": 200, "gamma2": 100}`` updated by ``given``.
    """
    out = dict(THESIS_OBSERVER)
    if model.n != 2:
        out["lambda1"] = 0.05
    out.update(given or {})
    return out


def thesis_gains(model, K4_over_Ks: float = 1.0, K3_over_Ks: float = 5.0) -> dict:
    """K1 = I, K2 = 50 I, K3 = 5 Ks, K4 = 1.0 Ks (5.7) for ``model`` (K3, K4 scalable)."""
    return {"K1": 1.0, "K2": 50.0, "K3": K3_over_Ks * model.stiffness, "K4": K4_over_Ks * model.stiffness}


#: Step [s] of the central difference that gives the link jerk q⃛1 (that of ``_common.link_jet``).
JET_STEP = 1e-6
#: Step [s] of the central differences of θd along the predicted motion (that of ``_common.derivatives_along``).
ALONG_STEP = 1e-4


def _steps() -> np.ndarray:
    """(hj, 2 hj, h, 2 h, h², then τ, τ²/2, τ³/6, τ⁴/24 for τ = +h and τ = -h): the doubles both paths use."""
    hj, h = JET_STEP, ALONG_STEP
    c = [hj, 2 * hj, h, 2 * h, h**2]
    for tau in (h, -h):
        c += [tau, tau**2 / 2, tau**3 / 6, tau**4 / 24]
    return np.array(c)


_STEPS = _steps()


def _shift(ref: ReferenceSample, k) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q1d, q̇1d, q̈1d) at t + τ by the 4th-order Taylor expansion (``ReferenceSample.shifted``), summed
    left to right with the coefficients k = (τ, τ²/2, τ³/6, τ⁴/24)."""
    t, c2, c3, c4 = k
    q, dq, ddq, d3, d4 = ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q
    return ((((q + t * dq) + c2 * ddq) + c3 * d3) + c4 * d4, ((dq + t * ddq) + c2 * d3) + c3 * d4,
            (ddq + t * d3) + c2 * d4)


def _quad(M, x) -> float:
    """xᵀ M x as numpy's pairwise sums ((M * x).sum(axis=-1) * x).sum() (the compiled kernel's order)."""
    return float(((M * x).sum(axis=-1) * x).sum())


class _ArmView:
    """``forward_dynamics`` of a :class:`LinkModel` with the interface :func:`link_jet` expects."""

    def __init__(self, links: LinkModel):
        self.links = links

    def forward_dynamics(self, q, v, tau, damping=None):
        return self.links.forward(q, v, tau)


# ============================================================================ shared machinery
class _Tracking(Law):
    """θd synthesis, its derivatives and the gains shared by the three laws."""

    measures = frozenset()

    def __init__(self, model, *, K1, K2, K3, K4, sample_time, P=None, derivatives="analytic",
                 native: bool = True):
        self.model = model
        self.n = model.n
        self.K1 = gain(K1, model, "K1")
        self.K2 = gain(K2, model, "K2")
        self.K3 = gain(K3, model, "K3")
        self.K4 = gain(K4, model, "K4")
        self.derivatives = check_mode(derivatives)
        self.T = check_sample_time(sample_time)
        self.links = LinkModel(model, P)  # the law's link parameters P (A5.4) or the estimate P̂
        self.P = self.links.P.copy()
        self.Ks, self.Jm, self.Dm = model.stiffness, model.rotor_inertia, model.motor_damping
        self._jet_model = SimpleNamespace(arm=_ArmView(self.links), stiffness=self.Ks, link_damping=self.links.D)
        self.d1 = BackwardDifference(self.T, self.n)
        self.d2 = BackwardDifference(self.T, self.n)
        self._log: dict[str, np.ndarray] = {}
        if not isinstance(native, (bool, np.bool_)):
            raise ConfigError(f"native must be True or False, got {native!r}")
        self.native = bool(native)
        self._twin = None
        self._twin_decided = False
        self._arm0 = None  # (link_regressor)

    def _kernel(self):
        """The compiled θd kernel (synced with ``self.links``), or None for the Python path; decided (and built)
        at each ``reset``, or at the first sample of a copy."""
        if not self._twin_decided:
            self._twin_decided = True
            self._twin = None
            if (self.native and self.derivatives == "analytic" and native.enabled()
                    and _native.supports(self.links)):
                self._twin = _native.twin(_native.LinksTwin, self.links, self.Ks, self.K1, self.K2, _STEPS)
                if self._twin is not None:
                    self._twin.set_gains(*self._kernel_gains())
        twin = self._twin
        if twin is not None:
            twin.sync(self.links)
        return twin

    def _kernel_gains(self):
        """The constant factors (6, n) and the feed-forward flag of the law's compiled sample
        (:meth:`LinksTwin.set_gains <flexarm.observers._native.LinksTwin.set_gains>`), taken when the kernel is
        set up (each ``reset``)."""
        return np.zeros((6, self.n)), False

    def __getstate__(self):
        """Copies and pickles leave the compiled kernel behind (the copy builds its own when it runs)."""
        state = self.__dict__.copy()
        state["_twin"], state["_twin_decided"] = None, False
        return state

    #: the law adapts P (then Y_d is formed every sample); otherwise θd comes from the law's link model
    adaptive = False

    # θd of (5.3.1)/(5.4.8)/(5.5.9) at (q1, v1) (measured or estimated) and parameters P
    def reference_terms(self, ref: ReferenceSample, q1, v1):
        """(q̇r, q̈r, s, e): e = q1 - q1d, q̇r = q̇1d - K1 e, q̈r = q̈1d - K1 ė, s = q̇1 - q̇r."""
        e = q1 - ref.q
        qr_dot = ref.dq - self.K1 * e
        qr_ddot = ref.ddq - self.K1 * (v1 - ref.dq)
        return qr_dot, qr_ddot, v1 - qr_dot, e

    def regressor_terms(self, ref: ReferenceSample, q1, v1):
        """(Y_d, s, e): Y_d (n, r + n) of (5.2.3) at (q1, q̇1, q̇r, q̈r), see :meth:`link_regressor`."""
        qr_dot, qr_ddot, s, e = self.reference_terms(ref, q1, v1)
        return self.link_regressor(q1, v1, qr_ddot, qr_dot), s, e

    def link_regressor(self, q1, v1, a, v_ref) -> np.ndarray:
        """Y_d (n, r + n) with Y_d [π_b; D] = M a + C(q1, q̇1) v_ref + G + D v_ref (``model.link_regressor``'s
        drop-zero columns) in two regressor passes instead of three: with C symmetric and bilinear in its
        velocities, Y(q1, (q̇1 + v_ref)/2, a) - Y₀(q1, (q̇1 - v_ref)/2, 0), Y₀ the regressor with gravity off
        (the compiled kernel's form; equal to ``model.link_regressor`` to round-off)."""
        arm = self.model.arm
        if self._arm0 is None:  # a private copy of the kinematics without gravity
            arm0 = arm.with_dynamic_parameters(arm.pi)
            g = arm0.model.gravity
            g.linear = np.zeros(3)
            arm0.model.gravity = g
            self._arm0 = arm0
        Y = arm.regressor(q1, 0.5 * (v1 + v_ref), a) - self._arm0.regressor(q1, 0.5 * (v1 - v_ref), np.zeros(self.n))
        return np.hstack([self.links.base.reduce(Y), np.diag(v_ref)])

    def theta_d(self, ref, q1, v1, P):
        Y, s, e = self.regressor_terms(ref, q1, v1)
        return Y @ P + self.Ks * ref.q - self.K2 * s, Y, s, e

    def theta_d_model(self, ref, q1, v1):
        """(θd, s, e) at the law's own parameters (``self.links``, = P when the law does not adapt): Y_d P
        evaluated as M q̈r + C(q1, q̇1) q̇r + G + D q̇r by RNEA, without forming Y_d (same value to
        round-off, ~3x cheaper)."""
        qr_dot, qr_ddot, s, e = self.reference_terms(ref, q1, v1)
        return self.links.slotine_li(q1, v1, qr_ddot, qr_dot) + self.Ks * ref.q - self.K2 * s, s, e

    def theta_d_derivatives(self, ref, q1, v1, q2, v2, P, dP=None):
        """(θd, θ̇d, θ̈d, Y_d, s, e) analytically or digitally (Y_d only for an adaptive law, else None)."""
        return self._theta_all(ref, q1, v1, q2, v2, P, dP)[:6]

    def _theta_all(self, ref, q1, v1, q2, v2, P, dP=None, mass: bool = False):
        """(θd, θ̇d, θ̈d, Y_d, s, e, M̂(q1) or None), compiled when the kernel is in use."""
        moving = self.adaptive and dP is not None and np.any(dP)  # θd = Y_d (P̂ + τ P̂̇) along the path
        if self.adaptive and not moving:
            self.links.set(P)  # (a no-op when the law set it already) θd from the link model at P̂
        twin = None if moving else self._kernel()
        if twin is not None:
            th, dth, ddth, s, e, M, Y = twin.theta_derivatives(ref, q1, v1, q2, v2, mass, self.adaptive)
            return th, dth, ddth, Y, s, e, M
        if moving:
            th, Y, s, e = self.theta_d(ref, q1, v1, P)
        else:
            th, s, e = self.theta_d_model(ref, q1, v1)
            Y = self.regressor_terms(ref, q1, v1)[0] if self.adaptive else None
        M = self.links.mass(q1) if mass else None
        if self.derivatives == "digital":
            dth = self.d1(th)
            return th, dth, self.d2(dth), Y, s, e, M
        # link jet (``_common.link_jet``): q̈1 = ABA(q1, q̇1, Ks (q2 - q1) - D q̇1), q⃛1 by a central difference
        lm, Ks, c = self.links, self.Ks, _STEPS
        dyn, D = lm.dynamics, lm.D

        def acc(a, b, x):
            return dyn.forward(a, b, Ks * (x - a) - D * b)

        hj = c[0]
        a1 = acc(q1, v1, q2)
        j1 = (acc(q1 + hj * v1, v1 + hj * a1, q2 + hj * v2) - acc(q1 - hj * v1, v1 - hj * a1, q2 - hj * v2)) / c[1]
        # θd at τ = ±h along q1(τ) = q1 + τ q̇1 + τ²/2 q̈1 + τ³/6 q⃛1 (``_common.derivatives_along``)
        f = []
        for k in (c[5:9], c[9:13]):
            t, c2, c3 = k[0], k[1], k[2]
            q = ((q1 + t * v1) + c2 * a1) + c3 * j1
            v = (v1 + t * a1) + c2 * j1
            rq, rdq, rddq = _shift(ref, k)
            if moving:
                f.append(self.theta_d(ReferenceSample(ref.t + t, rq, rdq, rddq, ref.d3q, ref.d4q, ref.x), q, v,
                                      P + t * dP)[0])
            else:
                f.append(self._theta_rows(rq, rdq, rddq, q, v))
        fp, fm = f
        return th, (fp - fm) / c[3], (fp - 2 * th + fm) / c[4], Y, s, e, M

    def _theta_rows(self, rq, rdq, rddq, q1, v1) -> np.ndarray:
        """θd of :meth:`theta_d_model` for the reference rows (q1d, q̇1d, q̈1d)."""
        e = q1 - rq
        qr_dot = rdq - self.K1 * e
        qr_ddot = rddq - self.K1 * (v1 - rdq)
        return self.links.slotine_li(q1, v1, qr_ddot, qr_dot) + self.Ks * rq - self.K2 * (v1 - qr_dot)

    def reset(self, t0, y, ref):
        """Start a run: the run's state (:meth:`_reset_state`, which subclasses extend), then the decision
        whether the compiled kernel is used, and its construction, now rather than at the first sample (a
        twin takes ~3 ms to build on a 7-DOF arm, three periods at 1 kHz; ``native`` and the gains are read
        here)."""
        self._reset_state(t0, y, ref)
        self._twin_decided = False
        self._kernel()

    def _reset_state(self, t0, y, ref):
        """The run's state at ``reset`` (the differentiators here)."""
        self.d1 = BackwardDifference(self.T, self.n)
        self.d2 = BackwardDifference(self.T, self.n)

    def internals(self):
        return self._log

    def _diff_state(self):
        if self.derivatives == "analytic":  # the differentiators are unused: no memory
            return np.zeros(0)
        return np.concatenate([self.d1.memory(), self.d2.memory()])

    def _set_diff_state(self, z):
        n = self.n
        if self.derivatives == "analytic":
            return
        self.d1.set_memory(z[:n])
        self.d2.set_memory(z[n:2 * n])


# ============================================================================ 5.3: full state
class FullStateTracking(_Tracking):
    """Nonadaptive tracking with link and motor measurements, (5.3.1) and (5.3.5).

        θd = Y_d(q1, q̇1, q̇r, q̈r) P + Ks q1d - K2 s_q                                            (5.3.1)
        u  = Jm Ks⁻¹ q̈rθ + Dm Ks⁻¹ q̇rθ - K4 Ks⁻¹ s_θ + (θd - Ks q1d)                             (5.3.5)

    Error dynamics (5.3.4), (5.3.6); Lyapunov function (5.3.7), logged as ``V``:
    V = ½{s_qᵀ M s_q + s_θᵀ Ks⁻¹Jm Ks⁻¹ s_θ + (e_q - e_kθ)ᵀ Ks (e_q - e_kθ)},
    V̇ = -s_qᵀ(K2 + D)s_q - s_θᵀKs⁻¹(Dm + K4)Ks⁻¹s_θ - (e_q - e_kθ)ᵀK1Ks(e_q - e_kθ) (re-derived: holds).
    The thesis gives no gains for this law; the motor velocity gain is Jm K1 + K4, so at a sample time
    T the velocity loop needs T (Jm K1 + K4) / Jm well below 2.

    Parameters
    ----------
    model : FlexibleJointArm
        Ks, Jm, Dm (A5.3), kinematics; link parameters from ``P`` (default: the model's).
    K1, K2, K3, K4 : float, (n,) or diagonal
        K1 [1/s], K2 [N m s/rad], K4 [N m s/rad] (K3 is unused by this law, accepted for symmetry).
    sample_time : float
        T [s] (digital derivatives).
    P : (r + n,), optional
        Link parameters [π_b; D].
    derivatives : "analytic" or "digital"
    native : bool
        Compute θd, θ̇d, θ̈d and M̂ in the compiled kernel (module docstring; bitwise identical to the Python
        path). True (default): when :func:`flexarm.native.enabled` and the kernel builds (else one warning and
        the Python path), decided at each ``reset``; False: the Python path.
    """

    measures = frozenset({"q1", "v1", "q2", "v2"})

    @classmethod
    def default(cls, model, *, sample_time, reference, bandwidth=None):
        """The law built from the model, the sample time and the reference (no thesis number).

        Gains K1, K2, K4 per joint from :func:`~flexarm.control.tracking_design.tracking_design` with
        ``law="full_state"`` (its motor velocity gain Jm K1 + Dm + K4 kept inside the sampling budget), link
        parameters the model's, analytic θ̇d, θ̈d. ``law.default_design`` holds the design.

        Parameters
        ----------
        model : FlexibleJointArm
        sample_time : float
            T [s].
        reference : Reference
            The motion to track (joint inertias M_ii and speeds along it).
        bandwidth : float, optional
            ω_b [rad/s], the retune knob; None: 0.5/T.
        """
        d = tracking_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth,
                            law="full_state")
        law = cls(model, **d.gains, sample_time=d.sample_time)
        law.default_design = d
        return law

    def __init__(self, model, *, K1=1.0, K2=50.0, K3=None, K4, sample_time=0.002, P=None, derivatives="analytic",
                 native: bool = True):
        super().__init__(model, K1=K1, K2=K2, K3=model.stiffness if K3 is None else K3, K4=K4,
                         sample_time=sample_time, P=P, derivatives=derivatives, native=native)

    def _kernel_gains(self):
        Ks, z = self.Ks, np.zeros(self.n)
        return np.array([self.Jm / Ks, self.Dm / Ks, self.K4 / Ks, self.Jm / Ks**2, z, z]), False

    def __call__(self, t, y, ref):
        q1, v1, q2, v2 = y.q1, y.v1, y.q2, y.v2
        twin = self._kernel()
        if twin is not None:  # the whole sample below, compiled
            u, th, ek, V = twin.full_state(ref, q1, v1, q2, v2)
            self._log = {"theta_d": th, "V": np.array([V]), "e_ktheta": ek}
            return u
        th, dth, ddth, _, s, e, M = self._theta_all(ref, q1, v1, q2, v2, self.P, mass=True)
        Ks, K1 = self.Ks, self.K1
        theta, dtheta = Ks * q2, Ks * v2
        e_th = theta - th
        qr_th_dot = dth - K1 * e_th
        qr_th_ddot = ddth - K1 * (dtheta - dth)
        s_th = dtheta - qr_th_dot
        u = self.Jm / Ks * qr_th_ddot + self.Dm / Ks * qr_th_dot - self.K4 / Ks * s_th + (th - Ks * ref.q)
        ek = e_th / Ks
        d = e - ek
        V = 0.5 * ((_quad(M, s) + float((s_th * (self.Jm / Ks**2 * s_th)).sum())) + float((d * (Ks * d)).sum()))
        self._log = {"theta_d": th, "V": np.array([V]), "e_ktheta": ek}
        return u

    def memory(self):
        return self._diff_state()

    def set_memory(self, z):
        self._set_diff_state(np.asarray(z, dtype=float))


# ============================================================================ 5.4: sliding observer
class ObserverTracking(_Tracking):
    """Nonadaptive tracking with the sliding observer, motor measurements only, (5.4.8) and (5.4.14).

        θd = Y_d(x̂1, x̂2, q̇r, q̈r) P + Ks q1d - K2 ŝ_q,   ŝ_q = x̂2 - q̇r,  q̇r = q̇1d - K1(x̂1 - q1d)  (5.4.8)
        u  = (θd - Ks q1d) + Dm Ks⁻¹ θ̇d - K3 e_kθ - K4 ė_kθ + κ Jm q̈2c + (1 - κ) Jm Ks⁻¹ θ̈d          (5.4.14)

    with e_kθ = q2 - Ks⁻¹θd, ė_kθ = q̇2 - Ks⁻¹θ̇d and q̈2c the sensors' motor acceleration (κ = 1 is the
    print, see the module docstring). The observer (5.4.2) gives x̂1, x̂2 from q2, q̇2, q̈2c and the held
    torque. Logged: ``q1_hat``, ``v1_hat``, ``theta_d``, ``e_ktheta``, ``q1c`` and ``V``, the Lyapunov
    function (5.4.18) evaluated on what the law knows,
    V̂ = ½{ŝ_qᵀM̂ŝ_q + wᵀM̂w + e_kθᵀ(Dm + K4)e_kθ + (ê_q - e_kθ)ᵀKs(ê_q - e_kθ)}, ê_q = x̂1 - q1d and
    w the observer's surrogate of x̃2 (:func:`flexarm.analysis.lyapunov_along` gives the true V after a run).

    Parameters
    ----------
    model : FlexibleJointArm
        Ks, Jm, Dm (A5.3) and the kinematics; link parameters ``P`` (A5.4; default the model's).
    K1, K2, K3, K4 : float, (n,) or diagonal
        K1 [1/s], K2 [N m s/rad], K3 [N m/rad], K4 [N m s/rad] (5.7: I, 50 I, 5 Ks, 1.0 Ks).
    observer : SlidingObserver, optional
        Default: the 5.7 observer built from the same model and P (gains ``observer_gains`` override).
    sample_time : float
        T [s].
    P : (r + n,), optional
        The law's link parameters P1 = [π_b; D] (A5.4: base parameters [kg, kg m, kg m²], then the link
        dampings [N m s/rad]) in θd and in the default observer's model; default the model's own
        (:meth:`LinkModel.nominal <flexarm.observers.LinkModel.nominal>`).
    derivatives : "analytic" or "digital"
        How θ̇d and θ̈d are obtained (module docstring).
    acceleration_feedback : float in [0, 1]
        κ (1: (5.4.14) as printed).
    observer_gains : dict, optional
        Keywords of the default observer that override the gains of thesis 5.7 (``Q`` [N m s/rad],
        ``lambda1`` [rad/s], ``gamma1`` [1/s], ``gamma2`` [1/s²]; see :func:`thesis_observer_gains`).
        Unused when ``observer`` is given.
    native : bool
        Run each sample (with the observer's update) in the compiled kernel (module docstring; bitwise
        identical to the Python path; the default observer gets the same setting). True (default): when
        :func:`flexarm.native.enabled` and the kernel builds (else one warning and the Python path), decided at
        each ``reset``; False: the Python path.
    """

    measures = frozenset({"q2", "v2", "a2"})

    @classmethod
    def default(cls, model, *, sample_time, reference, bandwidth=None):
        """The law built from the model, the sample time and the reference, in the working configuration.

        The structure of ``scenarios.ch5.WORKING`` (the motor inertia fed forward as Jm Ks⁻¹θ̈d, κ = 0: the
        measured-acceleration cancellation of (5.4.14) is unstable once sampled; K4 a small fraction of Ks),
        gains K1..K4 per joint from :func:`~flexarm.control.tracking_design.tracking_design`, the observer
        from :meth:`SlidingObserver.default <flexarm.observers.SlidingObserver.default>` with the same
        bandwidth, link parameters the model's, analytic θ̇d, θ̈d. ``law.default_design`` holds the design.

        Parameters
        ----------
        model : FlexibleJointArm
        sample_time : float
            T [s].
        reference : Reference
            The motion to track (joint inertias M_ii and speeds along it).
        bandwidth : float, optional
            ω_b [rad/s], the retune knob; None: 0.5/T.
        """
        d = tracking_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth)
        obs = SlidingObserver(model, sample_time=d.sample_time, **d.observer)
        law = cls(model, **d.gains, observer=obs, sample_time=d.sample_time, acceleration_feedback=0.0)
        law.default_design = d
        return law

    def __init__(self, model, *, K1=1.0, K2=50.0, K3, K4, observer=None, sample_time=0.002, P=None,
                 derivatives="analytic", acceleration_feedback: float = 1.0, observer_gains=None,
                 native: bool = True):
        super().__init__(model, K1=K1, K2=K2, K3=K3, K4=K4, sample_time=sample_time, P=P, derivatives=derivatives,
                         native=native)
        kappa = float(acceleration_feedback)
        if not (np.isfinite(kappa) and 0.0 <= kappa <= 1.0):
            raise ConfigError(f"acceleration_feedback must be in [0, 1], got {acceleration_feedback!r}")
        self.kappa = kappa
        if observer is None:
            observer = SlidingObserver(model, sample_time=sample_time, P=self.P, native=native,
                                       **thesis_observer_gains(model, observer_gains))
        if not set(observer.measures) <= set(self.measures):
            raise ConfigError(f"observer must be motor-only, it measures {sorted(observer.measures)}")
        if abs(observer.T - self.T) > 1e-12:
            raise ConfigError(f"observer sample_time {observer.T} differs from the law's {self.T}")
        self.observer = observer
        self._u_held = np.zeros(self.n)

    def _reset_state(self, t0, y, ref):
        super()._reset_state(t0, y, ref)
        self.observer.reset()
        self._u_held = np.zeros(self.n)  # the torque held before t0, handed to the observer's first update

    def _parameters(self):
        return self.P, None

    def _adapt(self, Y, s, w=None):
        pass

    def _kernel_gains(self):
        Ks, kappa = self.Ks, self.kappa
        return (np.array([self.Dm / Ks, self.K3, self.K4, kappa * self.Jm, (1.0 - kappa) * self.Jm / Ks,
                          self.Dm + self.K4]), kappa != 1.0)

    def __call__(self, t, y, ref):
        obs = self.observer
        if obs._init and type(obs).update is SlidingObserver.update and not self._moving():
            obs_twin = obs._kernel()
            twin = self._kernel() if obs_twin is not None else None
            if twin is not None:  # the observer's update and the whole sample below, compiled
                u = self._compiled_sample(obs, obs_twin, twin, y, ref)
                if u is not None:
                    return u
                # a non-finite torque: the sample again on the Python path (Pinocchio's own calls), which names
                # the non-finite input, or returns the same torque (a compiled step does not check its inputs)
                saved = self._twin, obs._twin
                self._twin = obs._twin = None  # (hidden for this sample; both stay decided)
                try:
                    return self._python_sample(t, y, ref)
                finally:
                    self._twin, obs._twin = saved
        return self._python_sample(t, y, ref)

    def _python_sample(self, t, y, ref):
        """``__call__`` with the observer's update and θd's derivatives each one call (compiled when their twins
        are in use, Pinocchio's from Python when not)."""
        obs = self.observer
        est = obs.update(t, y, self._u_held)  # data up to t_k, the torque held over [t_{k-1}, t_k)
        x1h, x2h = est.q1, est.v1
        P, dP = self._parameters()
        q2, v2 = y.q2, y.v2
        th, dth, ddth, Y, s, e, M = self._theta_all(ref, x1h, x2h, q2, v2, P, dP, mass=True)
        Ks = self.Ks
        ek = q2 - th / Ks
        dek = v2 - dth / Ks
        u = (th - Ks * ref.q) + self.Dm / Ks * dth - self.K3 * ek - self.K4 * dek + self.kappa * self.Jm * y.a2
        if self.kappa != 1.0:
            u = u + (1.0 - self.kappa) * self.Jm / Ks * ddth
        self._u_held = u
        w = obs.velocity_error_surrogate()
        d = e - ek
        V = 0.5 * (((_quad(M, s) + _quad(M, w)) + float((ek * ((self.Dm + self.K4) * ek)).sum()))
                   + float((d * (Ks * d)).sum()))
        self._log = {"q1_hat": x1h, "v1_hat": x2h, "q1c": est.extra["q1c"], "theta_d": th, "e_ktheta": ek,
                     "V": np.array([V])}
        self._adapt(Y, s, w)
        return u

    def _moving(self) -> bool:
        """θd's parameters move along the differentiation path (an adaptive law's Y_d P̂̇ term)."""
        return False

    def _compiled_sample(self, obs, obs_twin, twin, y, ref):
        """``__call__`` after the observer's first sample, in one compiled call (the same arithmetic; the
        observer twin was synced before ``_parameters``, as ``obs.update`` runs before it on the Python path);
        None, with nothing of the sample kept, when the torque is not finite."""
        if self.adaptive:
            self._parameters()  # (sets self.links to P̂)
            twin.sync(self.links)
        obs.u_prev = np.array(self._u_held, dtype=float)
        zi = obs._zi  # (the torque filter's state before this sample, for a redo)
        tau_s = obs._filtered_spring_torque(y)
        res = twin.observer_law(obs_twin, obs._prev, y.q2, y.v2, y.a2, obs.u_prev, tau_s, obs.x1_hat, obs.x2_hat, ref,
                                self.adaptive)
        if res is None:  # a non-finite torque, nothing of this sample kept: the Python path redoes it
            obs._zi = zi
            return None
        prev, x1h, x2h, q1c, count, zeta, u, th, ek, s, w, V, Y = res
        self._keep_sample(obs, obs_twin, prev, x1h, x2h, q1c, count, zeta, u)
        self._log = {"q1_hat": x1h, "v1_hat": x2h, "q1c": q1c, "theta_d": th, "e_ktheta": ek, "V": V}
        self._adapt(Y, s, w)
        return u

    def _keep_sample(self, obs, obs_twin, prev, x1h, x2h, q1c, count, zeta, u) -> None:
        """What a compiled sample leaves behind: the observer's memory and estimate, its rhs count and ζ, and the
        torque held over the next interval (as ``obs.update`` and ``__call__`` on the Python path)."""
        obs._prev, obs.x1_hat, obs.x2_hat, obs.q1c = prev, x1h, x2h, q1c
        obs.evaluations += count
        if obs_twin.robust:
            obs.last_zeta = obs_twin.last_zeta = zeta
        self._u_held = u

    def memory(self):
        return np.concatenate([self.observer.memory(), self._u_held, self._diff_state()])

    def set_memory(self, z):
        z = np.asarray(z, dtype=float)
        k, n = self.observer.memory().size, self.n
        self.observer.set_memory(z[:k])
        self._u_held = z[k:k + n].copy()
        self._set_diff_state(z[k + n:])


def scale_coordinates(box):
    """The linear map from a :class:`~flexarm.flexjoint.uncertainty.PhysicalBox`'s scales to P1 = [π_b; D].

    P1(σ) = B σ with σ = (link scales, damping scales) and B = [[K π_a, 0], [0, diag(D_model)]]
    (:meth:`PhysicalBox.parameters` is exactly this map); the columns of zero dampings (a zero-width
    component, the truth's damping known to be zero) are left out.

    Parameters
    ----------
    box : PhysicalBox

    Returns
    -------
    B : (r + n, a) ndarray
        The map [units of each parameter per unit scale].
    sigma0 : (a,) ndarray
        The scales of ``box.P0`` (dimensionless).
    lower, upper : (a,) ndarray
        The scale box [1 - spread, 1 + spread] (dampings: ± damping_spread), dimensionless.
    """
    atoms = np.asarray(box.atoms, dtype=float)
    damping = np.asarray(box.damping, dtype=float)
    r, a, n = atoms.shape[0], atoms.shape[1], damping.size
    B = np.zeros((r + n, a + n))
    B[:r, :a] = atoms
    B[r:, a:] = np.diag(damping)
    keep = np.concatenate([np.ones(a, dtype=bool), damping != 0.0])
    sigma0 = np.concatenate([box.scales0, box.damping_scales0])[keep]
    lower = np.concatenate([np.full(a, 1.0 - box.spread), np.full(n, 1.0 - box.damping_spread)])[keep]
    upper = np.concatenate([np.full(a, 1.0 + box.spread), np.full(n, 1.0 + box.damping_spread)])[keep]
    return B[:, keep], sigma0, lower, upper


def mismatch_velocity(model, reference, box, Q, *, samples: int = 64) -> np.ndarray:
    """The link velocity error [rad/s] per joint the sliding observer must carry on its surface when its link
    model is ``box.P0`` and the truth anywhere in the box, along ``reference``.

    On the sliding surface of (5.4.2) with a model error the reduced dynamics (5.4.4) read
    M̂ x̃̇2 = -(Ĉ + Q) x̃2 + M̂ Δβ, and along the motion (q̈1 = the true acceleration) M̂ Δβ = Y_d(q1, q̇1, q̈1)
    (P̂_obs - P) exactly (the same regressor as (5.2.3)); its quasi-steady value is x̃2 ≈ Q⁻¹ Y_d (P̂_obs - P).
    P is linear in the box's scales, so the largest |·|_i over the box is attained at a vertex:

        v_i = max_t Σ_a |(Y_d(t) B)_ia| (|σ0_a - 1| + spread_a) / Q_i,

    t over ``samples`` instants of the reference (q1d, q̇1d, q̈1d), B and σ0 of :func:`scale_coordinates`.

    Parameters
    ----------
    model : FlexibleJointArm
    reference : Reference
    box : PhysicalBox
    Q : (n,)
        The observer's Q of (5.4.4) [N m s/rad].
    samples : int

    Returns
    -------
    (n,) ndarray
    """
    B, sigma0, lower, upper = scale_coordinates(box)
    dev = np.abs(sigma0 - 1.0) + 0.5 * (upper - lower)
    rows = reference.sample(np.linspace(0.0, float(reference.duration), int(samples)))
    need = np.zeros(model.n)
    for q, dq, ddq in zip(rows["q"], rows["dq"], rows["ddq"], strict=True):
        YB = model.link_regressor(q, dq, ddq, v_ref=dq, drop_zero=True) @ B
        need = np.maximum(need, np.abs(YB) @ dev)
    return need / np.broadcast_to(np.asarray(Q, dtype=float), (model.n,))


# ============================================================================ 5.5: adaptive + robust observer
class AdaptiveObserverTracking(ObserverTracking):
    """Adaptive tracking with the robust sliding observer, motor measurements only: (5.5.9), (5.5.10), (5.4.14).

        θd = Y_d(x̂1, x̂2, q̇r, q̈r) P̂ + Ks q1d - K2 ŝ_q                                             (5.5.9)
        P̂̇  = -M_p⁻¹ Y_dᵀ ŝ_q,  projected onto the known box [lower, upper] (A5.5)                   (5.5.10)

    and u of (5.4.14) (see :class:`ObserverTracking`). Discretely P̂(k+1) = Π(P̂(k) - T Γ Y_dᵀ ŝ_q), Π the
    componentwise clip to the box: the projection never increases ‖P̂ - P‖ for a truth inside the box,
    so the estimates stay bounded whatever the observer errors (which the continuous proof assumes
    away). The analytic θ̇d includes the Y_d P̂̇ term. ``P_hat`` is logged.

    **Physical coordinates** (``scales``, what :meth:`default` uses). With a
    :class:`~flexarm.flexjoint.uncertainty.PhysicalBox` the law adapts the box's scale vector σ (one factor
    per link's inertial parameters, one per non-zero link damping) instead of the r + n components of P:
    P̂ = B σ̂ (:func:`scale_coordinates`) and

        σ̂̇ = -Γ_σ Bᵀ Y_dᵀ ŝ_q,  σ̂ clipped to [1 - spread, 1 + spread],      i.e.  P̂̇ = -(B Γ_σ Bᵀ) Y_dᵀ ŝ_q.

    This is (5.5.10) with M_p⁻¹ = B Γ_σ Bᵀ, positive semidefinite instead of definite: re-deriving (5.5.12)
    with a truth P = B σ (A5.5 for the box: the truth is a physical arm of it) and the Lyapunov term
    ½ (σ̂ - σ)ᵀ Γ_σ⁻¹ (σ̂ - σ) in place of ½ e_pᵀ M_p e_p, the cross term is (σ̂ - σ)ᵀ Bᵀ Y_dᵀ s_q = -e_pᵀ Y_dᵀ s_q,
    cancelled exactly as in the print. Two properties the rectangular box lacks follow: every σ̂ in the
    clip box is a physical arm (each link's pseudo-inertia scaled by σ_a > 0), so M̂ ⪰ (1 - spread) M_model
    is positive definite at every configuration without the ``min_inertia`` step shortening (skipped);
    and the estimate has a handful of well-scaled dimensionless coordinates instead of base parameters
    whose magnitudes span many decades (a nearly singular base map, e.g. the SO-101's wrist, gives
    components of ±68 kg m² that cancel in M), so the gradient is not dominated by directions the
    reference hardly excites. ``scales`` is logged; the memory holds σ̂ and σ̂̇ instead of P̂ and P̂̇.

    The parameters shared with :class:`ObserverTracking` mean the same here; ``P0`` takes the place of its ``P``.

    Parameters
    ----------
    model : FlexibleJointArm
        Ks, Jm, Dm (A5.3) and the kinematics (the structure of P1 = [π_b; D]); the estimate starts at ``P0``,
        not at the model's link parameters.
    P0 : (r + n,)
        Initial estimate P̂(0) (5.7: the "50 %" set); with ``scales``, that box's ``P0``.
    lower, upper : (r + n,)
        Known bounds of P (A5.5); P0 must lie inside.
    adaptation : float, (r + n,) or diagonal
        Γ = M_p⁻¹ (5.7: 0.4 I); with ``scales``, Γ_σ [1/(N m)], a scalar or one per scale (σ̂̇ [1/s] per
        unit of (Y_d B)ᵀ ŝ_q [N m rad/s]).
    scales : PhysicalBox, optional
        Adapt the physical scales of this box (see above) instead of P.
    K1, K2, K3, K4 : float, (n,) or diagonal
        K1 [1/s], K2 [N m s/rad], K3 [N m/rad], K4 [N m s/rad], as for :class:`ObserverTracking`.
    observer : RobustSlidingObserver, optional
        Default: built on the model with link parameters P0, the gains of thesis 5.7 (``observer_gains``
        override them) and the bounds ρ0..ρ3 of ``rho``.
    sample_time : float
        T [s].
    derivatives : "analytic" or "digital"
        How θ̇d and θ̈d are obtained (module docstring; the analytic one with the Y_d P̂̇ term, see
        ``differentiate_estimate``).
    acceleration_feedback : float in [0, 1]
        κ (1: (5.4.14) as printed).
    observer_follows_estimate : bool
        Feed P̂ to the observer's β̂, M̂ every sample (default False: the observer keeps the nominal P0
        and its robust term covers the box, as in the Δβ bound of 5.5.1).
    configurations : (N, n), optional
        Link configurations [rad] over which the default ``rho`` is bounded (:func:`robust_bounds`; None:
        16 random ones); also those of the ``min_inertia`` check when ``consistency_configurations`` is None.
    rho : RobustBounds or (ρ0, ρ1, ρ2, ρ3), optional
        Bounds of (5.5.6) for the default observer ([rad/s²], [1/(kg m²)], [1/s], [1/rad]); None:
        :func:`robust_bounds` over the box [lower, upper] along ``configurations`` (with the observer's
        model at P0 unless ``observer_follows_estimate``). Unused when ``observer`` is given.
    observer_gains : dict, optional
        Keywords of the default observer that override the gains of thesis 5.7 (see
        :func:`thesis_observer_gains`). Unused when ``observer`` is given.
    adaptation_velocity : "observer" or "surface"
        The velocity error that drives (5.5.10): the observer's ŝ_q (default, the print), or ŝ_q + w with w
        the observer's surrogate of x̃2 (on the sliding surface x2 = x̂2 + w, Remark 5.4.1).
    adapt_on_surface : bool
        Hold P̂ (a zero step and rate) at the samples where the observer is off its sliding surface
        (|q1c - x̂1| ≥ φ on a joint), where ŝ_q is no estimate of s_q; default False: adapt at every sample.
    min_inertia : float, optional
        Keep M̂(P̂) ⪰ min_inertia·I [kg m²] at the estimated configuration and the consistency configurations:
        a step that breaks it is halved up to four times, else not taken (only without ``scales``, whose
        estimates are physical by construction). P0 must satisfy it on the consistency configurations. None
        (default): no check.
    consistency_configurations : (N, n), optional
        Link configurations [rad] of the ``min_inertia`` check besides the current one; default
        ``configurations``.
    prediction_gain : float
        c >= 0 of a composite term: the adaptation's velocity error gets + c w (w ≈ x̃2 ≈ Q⁻¹ Y_d (P̂ - P) with
        an observer that follows P̂); 0 (default): off.
    differentiate_estimate : bool
        Include the Y_d P̂̇ term (the last step's rate of P̂) in the analytic θ̇d, θ̈d (default True); False
        treats P̂ as constant.
    native : bool
        Run each sample (the observer's update, θd, θ̇d, θ̈d, M̂, Y_d and, see :meth:`step_compiled`, the step
        of (5.5.10)) in the compiled kernel (module docstring; bitwise identical to the Python path; with a
        differentiated estimate, P̂̇ ≠ 0, the Python path; the default observer gets the same setting). True
        (default): when :func:`flexarm.native.enabled` and the kernel builds (else one warning and the Python
        path), decided at each ``reset``, which also fixes the step's constants (Γ, the
        box, the options) for the run; False: the Python path.
    """

    adaptive = True

    #: The adaptive structure :meth:`default` uses (that of ``scenarios.ch5.r3_adaptive`` with the observer on P̂(0)).
    DEFAULT_STRUCTURE: ClassVar[dict] = {"adaptation_velocity": "surface", "adapt_on_surface": True,
                                         "observer_follows_estimate": False, "differentiate_estimate": False}

    @classmethod
    def default(cls, model, *, sample_time, reference, bandwidth=None, spread: float = 0.3, box=None):
        """The law built from the model, the sample time and the reference, with a physical parameter box.

        * Gains K1..K4 and the observer's Q, Λ1, Γ1, Γ2 as :meth:`ObserverTracking.default` (κ = 0).
        * Box and initial estimate (A5.5): :func:`~flexarm.flexjoint.uncertainty.physical_box` of the model
          with ±``spread`` per link (every link's inertial parameters scaled by one factor, the dampings by
          their own): ``lower``/``upper`` the exact range of [π_b; D] over it, P̂(0) = its ``P0``, the
          physical arm with scales 1 ± spread/2 alternating link by link.
        * The estimate in the box's physical coordinates (``scales=box``, see the class docstring): σ̂(0) the
          scales of P̂(0), M̂ ⪰ (1 - spread) M positive definite along any run by construction;
          ``min_inertia`` = ½ (1 - spread) min λmin(M) of the model along the reference is kept as the
          stated floor (checked for P̂(0) at the reference's configurations).
        * Γ_σ = 1 / (t_f λmax(R)) I, R = mean_t (Y_d B)ᵀ (K2 + D + M_ii K1)⁻¹ (Y_d B) along q1d: with the link
          loop's quasi-static s_q ≈ (K2 + D + M K1)⁻¹ Y_d B (σ̂ - σ) the estimate error obeys σ̃̇ ≈ -Γ_σ R σ̃, so
          the best-excited direction converges at the rate 1/t_f and none faster (adaptation slower than
          the loop, which is what makes the check of the frozen loop the relevant one). A gain per
          parameter normalised by its own excitation, Γ_k = 1/(t_f R_kk), instead puts rates up to
          dim(P)/t_f on the coupled directions and boosts the hardly excited components by 1/R_kk, where
          the non-parametric part of ŝ_q (observer lag, sampling) drives them: on the SO-101 a third of the
          base parameters reached the box's faces within the 1 s move and the error grew. ``law.excitation``
          keeps R.
        * Λ1 of the observer at least :data:`LAMBDA1_MARGIN` × :func:`mismatch_velocity`: the observer keeps
          P̂(0) while the truth may be anywhere in the box, so on its sliding surface it must carry the
          velocity error x̃2 ≈ Q⁻¹ Y_d (P̂(0) - P) (Remark 5.4.1 needs |x̃2i| < λ1i). Below that the
          injection saturates at Λ1 and x̂1 settles off q1c by (Δβ - ω_o Λ1)/Γ2 (Γ2 = (0.02/T)² is
          small), a position bias the law then tracks with: the SO-101's wrist_flex needs 0.53 rad/s where the
          speed-based Λ1 gives 0.07, and ended 4.7 deg off (1.4 deg with the estimate held). Inside the
          boundary layer φ = Λ1 τ_b the injection's slope Λ1/φ = 1/τ_b does not depend on Λ1, so the larger
          Λ1 leaves the linearised loop where it is on the surface.
        * The adaptive structure of ``scenarios.ch5.r3_adaptive`` (:data:`DEFAULT_STRUCTURE`): (5.5.10)
          driven on the sliding surface (ŝ_q + w), held while the observer is off it, θ̇d without the Y_d P̂̇
          term; the observer keeps P̂(0) (following P̂ makes the sampled loop grow: radius 1.016 on the
          SCARA) and, as in ``r3_adaptive``, ρ0..ρ3 = 0: the Λ1 above covers the box's Δβ in the sliding
          injection, whose linearisation is the same, whereas the robust term (5.5.7), a second switch
          driven by the lagged surrogate w, makes the sampled loop grow (radius 1.0005 on a UR5 with
          catalogue drives at the default ``t_layer``). Pass ``observer=RobustSlidingObserver(..., rho=...)``
          to the constructor to use it.

        Parameters
        ----------
        model : FlexibleJointArm
            The nominal model (the box's centre).
        sample_time : float
            T [s].
        reference : Reference
            The motion to track.
        bandwidth : float, optional
            ω_b [rad/s], the retune knob; None: 0.5/T.
        spread : float
            Relative half-width of each link's scale (default ±30 %).
        box : PhysicalBox, optional
            Use this box (e.g. ``physical_box(model, spread, split_inertia=True)``) instead.
        """
        from flexarm.flexjoint.uncertainty import physical_box
        from flexarm.observers.defaults import reference_inertias

        d = tracking_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth)
        box = physical_box(model, spread) if box is None else box
        ri = reference_inertias(model, reference)
        qs = ri.configurations
        lam_min = min(float(np.linalg.eigvalsh(model.arm.M(q)).min()) for q in qs)
        min_inertia = 0.5 * (1.0 - box.spread) * lam_min
        B = scale_coordinates(box)[0]
        kv = d.gains["K2"] + np.asarray(model.link_damping, float) + ri.link_inertia * d.gains["K1"]
        R = np.zeros((B.shape[1], B.shape[1]))
        rows = reference.sample(np.linspace(0.0, reference.duration, qs.shape[0]))
        for q, dq, ddq in zip(qs, rows["dq"], rows["ddq"], strict=True):
            YB = model.link_regressor(q, dq, ddq, v_ref=dq, drop_zero=True) @ B
            R += YB.T @ (YB / kv[:, None]) / qs.shape[0]
        gamma = 1.0 / (float(reference.duration) * max(float(np.linalg.eigvalsh(R).max()), 1e-300))
        obs_gains = dict(d.observer)
        need = mismatch_velocity(model, reference, box, obs_gains["Q"])
        obs_gains["lambda1"] = np.maximum(obs_gains["lambda1"], LAMBDA1_MARGIN * need)
        observer = RobustSlidingObserver(model, sample_time=d.sample_time, P=box.P0, rho=(0.0, 0.0, 0.0, 0.0),
                                         **obs_gains)
        law = cls(model, P0=box.P0, lower=box.lower, upper=box.upper, adaptation=gamma, **d.gains, observer=observer,
                  sample_time=d.sample_time, acceleration_feedback=0.0, min_inertia=min_inertia,
                  consistency_configurations=qs[::max(1, qs.shape[0] // 4)], scales=box, **cls.DEFAULT_STRUCTURE)
        law.excitation = R
        law.default_design, law.default_box = d, box
        return law

    def __init__(self, model, *, P0, lower, upper, adaptation=0.4, K1=1.0, K2=50.0, K3, K4, observer=None,
                 sample_time=0.002, derivatives="analytic", acceleration_feedback: float = 1.0,
                 observer_follows_estimate: bool = False, configurations=None, rho=None, observer_gains=None,
                 adaptation_velocity: str = "observer", adapt_on_surface: bool = False, min_inertia=None,
                 consistency_configurations=None, prediction_gain: float = 0.0, differentiate_estimate: bool = True,
                 scales=None, native: bool = True):
        lo, hi = parameter_box(model, lower, upper)
        P0 = np.asarray(P0, dtype=float)
        if P0.shape != lo.shape or not np.all(np.isfinite(P0)):
            raise ConfigError(f"P0 has shape {P0.shape}, expected {lo.shape}, finite")
        if np.any(P0 < lo) or np.any(P0 > hi):
            raise ConfigError("P0 must lie inside the bounds [lower, upper]")
        self.scales = scales
        if scales is None:  # the estimate is P̂ itself, box [lower, upper]
            self._basis = None
            self._c0, self._c_lo, self._c_hi = P0.copy(), lo, hi
        else:  # the estimate is the scale vector σ̂ of a PhysicalBox, P̂ = B σ̂
            B, c0, c_lo, c_hi = scale_coordinates(scales)
            if B.shape[0] != lo.size:
                raise ConfigError(f"scales has {B.shape[0]} parameters, the model {lo.size}")
            if not np.allclose(B @ c0, P0, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(P0).max()))):
                raise ConfigError("P0 must be the scales' initial estimate (PhysicalBox.P0) when scales is given")
            self._basis, self._c0, self._c_lo, self._c_hi = B, c0, c_lo, c_hi
            P0 = dot_rows(B, c0)  # P̂ is B σ̂ throughout (the same floating-point map as every later sample)
        size = self._c0.size
        a = np.asarray(adaptation, dtype=float)
        if a.ndim == 2:
            if a.shape != (size, size) or np.any(a - np.diag(np.diag(a))):
                raise ConfigError(f"adaptation must be a scalar, ({size},) or diagonal ({size}, {size}), "
                                  f"got shape {a.shape}")
            a = np.diag(a).copy()
        a = np.broadcast_to(a, (size,)).copy() if a.ndim <= 1 and a.size in (1, size) else None
        if a is None or not np.all(np.isfinite(a)) or np.any(a <= 0):
            what = "parameter" if scales is None else "scale"
            raise ConfigError(f"adaptation must be finite and > 0, a scalar or one per {what} ({size}), "
                              f"got {adaptation!r}")
        self.lower, self.upper, self.gamma = lo, hi, a
        if adaptation_velocity not in ("observer", "surface"):
            raise ConfigError(f"adaptation_velocity must be 'observer' or 'surface', got {adaptation_velocity!r}")
        self.adaptation_velocity = adaptation_velocity
        self.adapt_on_surface = bool(adapt_on_surface)
        c = float(prediction_gain)
        if not (np.isfinite(c) and c >= 0):
            raise ConfigError(f"prediction_gain must be finite and >= 0, got {prediction_gain!r}")
        self.prediction_gain = c
        self.differentiate_estimate = bool(differentiate_estimate)
        qs = consistency_configurations if consistency_configurations is not None else configurations
        self._check_q = np.zeros((0, model.n)) if qs is None else np.atleast_2d(np.asarray(qs, dtype=float))
        self._probe = LinkModel(model, P0)
        if min_inertia is not None:
            m = float(min_inertia)
            if not (np.isfinite(m) and m > 0):
                raise ConfigError(f"min_inertia must be finite and > 0 [kg m²], got {min_inertia!r}")
            if self._check_q.size and self._probe.check_positive(self._check_q) < m:
                raise ConfigError(f"P0 gives λmin(M̂) = {self._probe.check_positive(self._check_q):.4g} < min_inertia "
                                  f"= {m} on the consistency configurations")
            min_inertia = m
        self.min_inertia = min_inertia
        if observer is None:
            if rho is None:
                rho = robust_bounds(model, lo, hi, P_model=None if observer_follows_estimate else P0,
                                    configurations=configurations)
            observer = RobustSlidingObserver(model, sample_time=sample_time, P=P0, rho=rho, native=native,
                                             **thesis_observer_gains(model, observer_gains))
        super().__init__(model, K1=K1, K2=K2, K3=K3, K4=K4, observer=observer, sample_time=sample_time, P=P0,
                         derivatives=derivatives, acceleration_feedback=acceleration_feedback, native=native)
        self.P0 = P0.copy()
        self.P_hat = P0.copy()
        self.follow = bool(observer_follows_estimate)
        self._dP = np.zeros(P0.size)
        self._c = self._c0.copy()  # the adapted coordinates: P̂ itself, or σ̂ (``scales``)
        self._dc = np.zeros(size)
        self._step = False  # the step of (5.5.10) runs in the compiled sample (decided with the kernel)
        self._twin_estimate = None  # (ĉ, P̂) the compiled twin holds and has realised; None: it holds the links'

    @property
    def rho(self):
        """The observer's robust bounds (ρ0, ρ1, ρ2, ρ3) of (5.5.6), a (4,) array ([rad/s²], [1/(kg m²)],
        [1/s], [1/rad]); None for an observer without them (a plain :class:`SlidingObserver`)."""
        return getattr(self.observer, "rho", None)

    def frozen(self) -> AdaptiveObserverTracking:
        """A copy of this law whose estimate is held (Γ = 0, P̂ stays at P̂(0)): the certainty-equivalence
        loop that :func:`flexarm.analysis.checked_law` linearises (see :mod:`flexarm.analysis.pre_run`).

        Everything else is the law itself: the same gains, observer, box projection and the same
        :meth:`memory` layout (observer, held torque, differentiators, P̂ and P̂̇, or σ̂ and σ̂̇ with ``scales``).
        With Γ = 0 the step of (5.5.10) is zero, so the estimate stays exactly where it is and its rate is 0:
        the one-period map is block triangular in the estimate, whose r + n (or dim σ) eigenvalues sit
        exactly at 1 (the check counts them as neutral estimate modes) and those of its rate at 0; the
        remaining ones are the loop with the parameters P̂(0). With Γ > 0
        instead, the slow coupling of the estimate to the loop moves them to 1 ± 1e-6 or so, which no
        margin can tell from a growing mode. Adaptation slower than the loop (Γ sets the rate 1/t_f,
        see :meth:`default`) is what makes the frozen loop the relevant one.

        The copy owns its mutable parts (observer, link models, differentiators), so running or
        linearising it leaves this law untouched.
        """
        import copy

        law = copy.copy(self)
        law.gamma = np.zeros_like(self.gamma)
        obs = copy.copy(self.observer)
        obs.links = LinkModel(self.model, self.observer.links.P)
        law.observer = obs
        law.links = LinkModel(self.model, self.P0)
        law._jet_model = SimpleNamespace(arm=_ArmView(law.links), stiffness=self.Ks, link_damping=law.links.D)
        law._probe = LinkModel(self.model, self.P0)
        law._log = {}
        law.reset(0.0, None, None)
        return law

    def _reset_state(self, t0, y, ref):
        super()._reset_state(t0, y, ref)
        self.P_hat = self.P0.copy()
        self._dP = np.zeros_like(self.P0)
        self._c = self._c0.copy()
        self._dc = np.zeros_like(self._c0)
        self._twin_estimate = None
        self.links.set(self.P_hat)

    def __getstate__(self):
        """Copies and pickles leave the compiled kernel and what it holds behind."""
        state = super().__getstate__()
        state["_step"], state["_twin_estimate"] = False, None
        return state

    @property
    def scale_estimate(self):
        """σ̂, the link (and damping) scales the law adapts when built with ``scales`` (else None)."""
        return None if self._basis is None else self._c.copy()

    def _to_parameters(self, c):
        """P̂ of the adapted coordinates: c itself, or B σ̂ with each row summed left to right (the compiled
        step's order, ``dot_rows``)."""
        return c if self._basis is None else dot_rows(self._basis, c)

    def _moving(self) -> bool:
        return self.differentiate_estimate and bool(np.any(self._dP))

    def _parameters(self):
        self.links.set(self.P_hat)
        if self._twin_estimate is not None and self._twin is not None:
            # the twin realised its own P̂ (compiled steps); this sample's θd is the link model's
            self._twin_estimate = None
            self._twin.push(self.links)
        if self.follow:
            self.observer.set_parameters(self.P_hat)
        return self.P_hat, (self._dP if self.differentiate_estimate else None)

    def step_compiled(self) -> bool:
        """Whether the adaptive step of (5.5.10) can run inside the compiled sample (with the kernel in use):
        the observer keeps its own link parameters (``observer_follows_estimate=False``) and no
        ``min_inertia`` step shortening applies (it is skipped with ``scales``). Any ``adaptation_velocity``,
        ``adapt_on_surface``, ``prediction_gain`` and ``differentiate_estimate`` (a sample whose θd moves with
        P̂̇ ≠ 0 runs the Python path in any case). Otherwise the compiled sample stops at Y_d and the step is
        Python's."""
        return not self.follow and (self._basis is not None or self.min_inertia is None)

    def _kernel(self):
        """The compiled kernel (:meth:`ObserverTracking._kernel`); on the decision after each ``reset`` it also
        gets the constants of the adaptive step (:meth:`step_compiled`): Γ, the clip box, the basis, T, the
        observer's φ and the options, as they are then."""
        fresh = not self._twin_decided
        twin = super()._kernel()
        if fresh:
            self._twin_estimate = None
            self._step = twin is not None and self.step_compiled()
            if self._step:
                twin.set_adaptive(self.links, self._basis, self.gamma, self._c_lo, self._c_hi, self.T,
                                  self.observer.phi, surface=self.adaptation_velocity == "surface",
                                  on_surface=self.adapt_on_surface, prediction=self.prediction_gain)
        return twin

    def _compiled_sample(self, obs, obs_twin, twin, y, ref):
        """``__call__`` after the observer's first sample in one compiled call, the adaptive step of (5.5.10)
        included (:meth:`step_compiled`; else :meth:`ObserverTracking._compiled_sample` and the Python step).

        The twin then realises the next P̂ itself (π = π0 + K⁺(π_b - K π0), :meth:`LinkModel.set`'s sums) and
        keeps it for the next sample; ``self.links`` is left where it was (nothing reads it on this path) and
        is set again, and pushed, whenever P̂ or σ̂ is not the twin's own: after ``reset``, ``set_memory`` or a
        Python sample. The same arithmetic in the same order as the Python path (``tests/test_native_observer.py``).
        """
        if not self._step:
            return super()._compiled_sample(obs, obs_twin, twin, y, ref)
        held = self._twin_estimate
        handover = None
        if held is None or held[0] is not self._c or held[1] is not self.P_hat:
            self.links.set(self.P_hat)  # (ConfigError for a non-finite P̂, as on the Python path)
            twin.push(self.links)
            handover = (self._c, self.P_hat)
        obs.u_prev = np.array(self._u_held, dtype=float)
        zi = obs._zi
        tau_s = obs._filtered_spring_torque(y)
        res = twin.adaptive_law(obs_twin, obs._prev, y.q2, y.v2, y.a2, obs.u_prev, tau_s, obs.x1_hat, obs.x2_hat, ref,
                                handover)
        if res is None:  # (as ObserverTracking._compiled_sample; the twin's P̂ pushed again next time)
            obs._zi = zi
            self._twin_estimate = None
            return None
        prev, x1h, x2h, q1c, count, zeta, u, th, ek, _, _, V, c, P, dc, dP, status = res
        self._keep_sample(obs, obs_twin, prev, x1h, x2h, q1c, count, zeta, u)
        log = {"q1_hat": x1h, "v1_hat": x2h, "q1c": q1c, "theta_d": th, "e_ktheta": ek, "V": V,
               "P_hat": self.P_hat}  # (P̂ and σ̂ of this sample: arrays never written in place)
        if self._basis is not None:
            log["scales"] = self._c
        self._log = log
        self._c, self._dc, self.P_hat, self._dP = c, dc, P, dP
        self._twin_estimate = None if status == 2 else (c, P)  # (2: a non-finite P̂, not realised)
        return u

    def _consistent(self, P, q_now) -> bool:
        """M̂(P) ⪰ min_inertia·I at the current configuration and the consistency configurations."""
        lm = self._probe
        lm.set(P)
        shift = self.min_inertia * np.eye(self.n)
        for q in (q_now, *self._check_q):
            try:
                np.linalg.cholesky(lm.mass(q) - shift)
            except np.linalg.LinAlgError:
                return False
        return True

    def _adapt(self, Y, s, w=None):
        self._log["P_hat"] = self.P_hat.copy()
        if self._basis is not None:
            self._log["scales"] = self._c.copy()
        obs = self.observer
        if w is None:  # (the compiled sample hands over the same w)
            w = obs.velocity_error_surrogate()
        if self.adaptation_velocity == "surface":  # x2 = x̂2 + Λ1 sgn(x̃1) on the sliding surface (Remark 5.4.1)
            s = s + w
        if self.prediction_gain:  # composite term: w ≈ x̃2 ≈ Q⁻¹ Y (P̂ - P) (observer following P̂)
            s = s + self.prediction_gain * w
        if self.adapt_on_surface and (np.abs(obs.q1c - obs.x1_hat) >= obs.phi).any():
            self._dP = np.zeros_like(self.P_hat)  # off the surface ŝ_q is no estimate of s_q: hold P̂
            self._dc = np.zeros_like(self._c)
            return
        # Y_dᵀ ŝ_q, or Bᵀ Y_dᵀ ŝ_q, each column summed top to bottom (dot_cols: the compiled step's order)
        g = dot_cols(Y, s) if self._basis is None else dot_cols(self._basis, dot_cols(Y, s))
        new = np.minimum(np.maximum(self._c + self.T * (-self.gamma * g), self._c_lo), self._c_hi)  # (5.5.10), clipped
        if self.min_inertia is not None and self._basis is None:  # keep M̂ positive definite (shorter steps)
            step = new - self._c
            for _ in range(4):
                if self._consistent(new, obs.x1_hat):
                    break
                step = 0.5 * step
                new = self._c + step
            else:
                new = self._c.copy()
        self._dc = (new - self._c) / self.T
        self._c = new
        P = self._to_parameters(new)
        self._dP = (P - self.P_hat) / self.T
        self.P_hat = P

    def memory(self):
        """(ObserverTracking's memory, the adapted coordinates P̂ or σ̂, their last rate)."""
        return np.concatenate([super().memory(), self._c, self._dc])

    def set_memory(self, z):
        z = np.asarray(z, dtype=float)
        size = self._c0.size
        super().set_memory(z[:-2 * size])
        self._c = z[-2 * size:-size].copy()
        self._dc = z[-size:].copy()
        self.P_hat = self._to_parameters(self._c)
        self._dP = self._to_parameters(self._dc)


__all__ = ["LAMBDA1_MARGIN", "THESIS_GAINS", "THESIS_OBSERVER", "AdaptiveObserverTracking", "FullStateTracking",
           "ObserverTracking", "RobustBounds", "mismatch_velocity", "scale_coordinates", "thesis_gains",
           "thesis_observer_gains"]
