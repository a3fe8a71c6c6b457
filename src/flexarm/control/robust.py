"""Robust control with link and motor feedback, thesis chapter 4 ((4.3.3), (4.3.4), (4.3.13), Remark 4.3.1).

Signs: the same consistent set as chapter 3 (:mod:`flexarm.control.adaptive`): e = q_d - q,
q̇r = q̇_d + Λe, s = q̇r - q̇, +K_D s. With nominal P̄ = [K̄s | P̄1 | P̄2] and per-parameter bounds
|P_i - P̄_i| ≤ ρ_i (Remark 4.3.1; zero for a parameter taken as known) the law is

    0 = Y_d1 (P̄1 + U_p1) + Y_kd1 (K̄s + U_k1) + K_D1 s1          (row 1 of (4.3.3) → q2d, (4.3.13))
    u = Y_d2 (P̄2 + U_p2) + Y_kd2 (K̄s + U_k2) + K_D2 s2           (row 2)
    U_·,i = ρ_i ξ_i / (|ξ_i| + δ(t)),  ξ = Y_d1ᵀs1, Y_d2ᵀs2, Y_kd1ᵀs1, Y_kd2ᵀs2,  δ(t) = γ1 e^(-γ2 t)

with Y_d1 P1 = M q̈r1 + C q̇r1 + G + D q̇r1 (base-parameter Slotine-Li regressor, any URDF),
Y_d2 P2 = Jm q̈r2 + Dm q̇r2, Y_kd1 = diag(q1d - q2d) = -Y_kd2.

δ(t): (4.3.4) prints γ1 e^(-γ2 t), (4.3.10)-(4.3.12) and Remark 4.3.1 print γ1 e^(-γ1 t); flexarm uses
**γ1 e^(-γ2 t)** (two independent parameters: γ1 the boundary-layer width, γ2 its decay; γ2 = 0 keeps a
constant layer). With V = ½s1ᵀM s1 + ½s2ᵀJm s2 + ½(e1 - e2)ᵀKs(e1 - e2) (4.3.5):

    V̇ ≤ -s1ᵀ(K_D1 + D)s1 - s2ᵀ(K_D2 + Dm)s2 - (e1 - e2)ᵀΛKs(e1 - e2) + δ(t) (Σρ1 + Σρ2 + 2Σρk),

each robust pair contributing ρ_i|ξ_i|δ/(|ξ_i| + δ) ≤ ρ_i δ; the stiffness bounds count twice (U_k1
and U_k2; the thesis sums them once). V is therefore not monotone: its increase is bounded by the
logged allowance ``V_allowance`` = Σ_i ρ_i|ξ_i|δ/(|ξ_i| + δ) (per sample; ``V_allowance_max`` =
δ(t)(Σρ1 + Σρ2 + 2Σρk) is the bound of the theorem).

The implicit q2d. K̂s = K̄s + U_k1 depends on q2d through ξ_k1 = (q1d - q2d)s1, so row 1 is, per joint,
with w = q2d - q1d, τ = Y_d1(P̄1 + U_p1) + K_D1 s1 (independent of q2d) and a = s1:

    h(w) = K̄s w - ρk a w² / (|a w| + δ) = τ.

dh/dw = K̄s - ρk z(|z| + 2δ)/(|z| + δ)², z = a w, lies in [K̄s - ρk, K̄s + ρk], so for ρk < K̄s (enforced)
h is strictly increasing with h(0) = 0: exactly one root, of the sign of τ. On that branch it is the
positive root m = |w| of α(K̄s - c)m² + (K̄s δ - |τ|α)m - |τ|δ = 0 with α = |a|, c = ρk sgn(aτ), taken in
the cancellation-free form; δ → 0 gives the switching limit m = |τ|/(K̄s - c).

q̇2d, q̈2d: ``"digital"`` (backward differences, as in 4.5) or ``"analytic"`` (q2d is a function of
(t, q1, q̇1) only, so :func:`derivatives_along` of (τ, K̂s) along the motion predicted by ``jet_model``,
then :func:`desired_motor_trajectory`). With small γ1 the U terms are nearly switches on q2d; its second
derivative then carries large spikes into u (Jm q̈2d): watch ``max_abs_u`` and ``rms_du``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from flexarm.control._common import (
    BackwardDifference,
    LinkMotorLaw,
    derivatives_along,
    desired_motor_trajectory,
    dot_cols,
    dot_rows,
    finite_sum,
    link_jet,
    link_regressor,
    native_frame,
    shift,
    vdot,
)
from flexarm.control.adaptive import parameter_vector
from flexarm.errors import ConfigError


def implicit_motor_offset(tau, a, ks_bar, rho_k, delta):
    """Solve K̄s w - ρk a w²/(|a w| + δ) = τ for w (per joint, vectorised); returns (w, K̂s = K̄s + U_k1).

    Unique root for ρk < K̄s, δ > 0 (see module docstring)."""
    tau, a = np.asarray(tau, dtype=float), np.asarray(a, dtype=float)
    alpha, mag = np.abs(a), np.abs(tau)
    c = rho_k * np.sign(a * tau)
    A = alpha * (ks_bar - c)
    B = ks_bar * delta - mag * alpha
    disc = np.sqrt(B * B + 4.0 * A * mag * delta)
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where(B >= 0, 2.0 * mag * delta / (B + disc), (disc - B) / (2.0 * np.where(A > 0, A, 1.0)))
    m = np.where(mag > 0, m, 0.0)
    w = np.sign(tau) * m
    z = a * w
    ks_hat = ks_bar - rho_k * z / (np.abs(z) + delta)                 # K̄s + U_k1, U_k1 = ρk ξ/(|ξ|+δ), ξ = -z
    return w, ks_hat


def relative_bounds(param, fractions: Mapping[str, float], nominal=None) -> np.ndarray:
    """Absolute per-parameter bounds ρ (size,) from relative ones: ``{"link": 0.5, "stiffness": 0.5}``
    gives ρ_i = 0.5 |P̄_i| for those parameters, 0 elsewhere (Remark 4.3.1, section 4.5)."""
    nominal = param.values if nominal is None else np.asarray(nominal, dtype=float)
    rho = np.zeros(param.size)
    for key, frac in fractions.items():
        if not (np.isfinite(frac) and frac >= 0):
            raise ConfigError(f"relative bound of {key!r} must be finite and >= 0, got {frac}")
        idx = param.index((key,))
        rho[idx] = frac * np.abs(nominal[idx])
    return rho


#: Relative bound of the default construction on the link parameters, |P - P̄| ≤ 0.2 |P̄| (Remark 4.3.1).
DEFAULT_RELATIVE_BOUND = 0.2


class RobustController(LinkMotorLaw):
    """Robust law of chapter 4 with continuous robust terms (module docstring).

    Parameters
    ----------
    model : FlexibleJointArm
        The nominal model P̄ (Ks, link inertias and damping, Jm, Dm).
    sample_time : float
        Control period T [s] (digital differentiation; checked against the simulator's).
    lam, kd1, kd2 : float or (n,)
        Λ, K_D1, K_D2 > 0 (section 4.5 uses chapter 3's Λ = 10, K_D = 40).
    bounds : (size,) array or mapping name/group -> absolute bound, optional
        ρ_i >= 0 per parameter of ``model.parameterization()`` (order [Ks | π_b, D | Jm, Dm]); zero for
        known parameters. None: all zero, i.e. the nominal law without robust terms.
    relative_bounds : mapping name/group -> fraction, optional
        Alternative to ``bounds``: ρ_i = fraction × |P̄_i| (section 4.5: 0.3, 0.5).
    gamma1, gamma2 : float
        δ(t) = γ1 e^(-γ2 t); γ1 > 0, γ2 >= 0 (thesis experiments: 0.01, 0.1).
    derivatives : "digital" or "analytic"
        How q̇2d and q̈2d are obtained (module docstring): backward differences of q2d at the sample rate,
        or the chain rule along the motion predicted by ``jet_model``.
    jet_model : FlexibleJointArm, optional
        The model that predicts the link acceleration q̈1 and jerk q⃛1 from (q1, q̇1, q2, q̇2) in the analytic
        mode (its Ks, D and link dynamics); default ``model``. Unused in the digital mode.
    fd_step : float
        Step h [s] of the central differences (``derivatives_along``) in the analytic mode (smaller for
        small γ1: the U terms change over a time ~ δ/|ξ̇|).
    truth : FlexibleJointArm, optional
        The plant, **only** for the logged Lyapunov function (4.3.5); default ``model``.
    native : bool
        Run the analytic mode's step compiled (``flexarm.control._native_laws``, bitwise the same
        results) when the kernel is available; False forces the Python path (the reference), as does
        ``FLEXARM_NATIVE=0``.

    Notes
    -----
    Logged internals: ``V``, ``V_allowance``, ``V_allowance_max``, ``Ks_hat`` (K̄s + U_k1), ``U_p1``, ``U_p2``,
    ``U_k1``, ``U_k2``, ``q2d``, ``dq2d``, ``ddq2d``, ``s1``, ``s2``.
    """

    def __init__(self, model, *, sample_time: float, lam=10.0, kd1=40.0, kd2=40.0, bounds=None,
                 relative_bounds: Mapping[str, float] | None = None, gamma1: float = 0.01, gamma2: float = 0.1,
                 derivatives: str = "digital", jet_model=None, truth=None, fd_step: float = 1e-4,
                 native: bool = True):
        self.native = bool(native)
        if not (np.isfinite(fd_step) and fd_step > 0):
            raise ConfigError(f"fd_step must be finite and > 0 [s], got {fd_step}")
        self.fd_step = float(fd_step)
        self._setup(model, sample_time=sample_time, lam=lam, kd1=kd1, kd2=kd2, derivatives=derivatives,
                    jet_model=jet_model, truth=truth)
        if not (isinstance(gamma1, (int, float)) and np.isfinite(gamma1) and gamma1 > 0):
            raise ConfigError(f"gamma1 must be finite and > 0 (it keeps the robust terms continuous), got {gamma1!r}")
        if not (isinstance(gamma2, (int, float)) and np.isfinite(gamma2) and gamma2 >= 0):
            raise ConfigError(f"gamma2 must be finite and >= 0, got {gamma2!r}")
        self.gamma1, self.gamma2 = float(gamma1), float(gamma2)
        self.param = param = model.parameterization()
        if bounds is not None and relative_bounds is not None:
            raise ConfigError("give either bounds (absolute) or relative_bounds, not both")
        if relative_bounds is not None:
            rho = _relative(param, relative_bounds)
        elif bounds is None:
            rho = np.zeros(param.size)
        elif isinstance(bounds, Mapping):
            rho = np.zeros(param.size)
            for key, val in bounds.items():
                idx = param.index((key,))
                rho[idx] = parameter_vector(val, tuple(param.names[i] for i in idx), f"bounds[{key!r}]")
        else:
            arr = np.asarray(bounds, dtype=float)
            if arr.shape != (param.size,):
                raise ConfigError(f"bounds has shape {arr.shape}, expected ({param.size},), one per parameter "
                                  f"{list(param.names)}")
            rho = parameter_vector(arr, param.names, "bounds")
        groups = np.array(param.groups)
        self.i_ks = np.flatnonzero(groups == "stiffness")
        self.i_link = np.flatnonzero(groups == "link")
        self.i_motor = np.flatnonzero(groups == "motor")
        self.rho = rho
        self.p_bar = param.values.copy()
        bad = rho[self.i_ks] >= self.p_bar[self.i_ks]
        if np.any(bad):
            raise ConfigError(f"stiffness bounds must be smaller than the nominal stiffness (K̂s = K̄s + U_k1 must "
                              f"stay > 0): bounds {rho[self.i_ks]}, nominal {self.p_bar[self.i_ks]}")
        self.rho_sum = float(rho[self.i_link].sum() + rho[self.i_motor].sum() + 2 * rho[self.i_ks].sum())
        self.reset(0.0, None, None)

    @classmethod
    def default(cls, model, *, sample_time: float, reference, bandwidth: float | None = None,
                truth=None) -> RobustController:
        """The chapter 4 law designed from the model, the sample time and the reference.

        Λ, K_D1, K_D2 and ``derivatives="analytic"`` as :meth:`AdaptiveController.default` (K_D1 from the
        apparent link inertia 1/(M⁻¹)_ii, so that a joint coupled to its neighbours does not get a link loop
        many times faster than ω_i, which excites the drive's free mode near Nyquist; a faster motor loop
        inside its sampled limit). Robust terms on the link parameters
        [π_b, D] with bounds ρ_j = :data:`DEFAULT_RELATIVE_BOUND` |P̄_j| (relative to the model); a constant
        boundary layer (γ2 = 0: a decaying one ends as a switch, which chatters under a zero-order hold)
        γ1 = Σ_j ρ_j ⟨|Y_j|²⟩ / mean(K_D1), so that inside the layer the robust terms add at most about K_D1
        to the s1 feedback (ξ_j = Y_jᵀs1, U_j ≈ ρ_j ξ_j/δ; ⟨|Y_j|²⟩ the squared RMS of the regressor column
        along the reference).

        Parameters
        ----------
        model : FlexibleJointArm
            The nominal model P̄.
        sample_time : float
            T [s].
        reference : Reference
        bandwidth : float, optional
            The fastest joint's link bandwidth [rad/s]; None: derived.
        truth : FlexibleJointArm, optional
            Only for the logged Lyapunov function.
        """
        from flexarm.control.defaults import attach, link_motor_gains, regressor_scale

        d, lam, kd1, kd2 = link_motor_gains(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth)
        param = model.parameterization()
        rho = relative_bounds(param, {"link": DEFAULT_RELATIVE_BOUND})[param.index(("link",))]
        gamma1 = float(np.sum(rho * regressor_scale(model, reference) ** 2)) / float(np.mean(kd1))
        if not gamma1 > 0:
            raise ConfigError("RobustController.default: the link regressor vanishes along the reference "
                              "(no robust term to scale); give the bounds and gamma1 yourself")
        return attach(cls(model, sample_time=sample_time, lam=lam, kd1=kd1, kd2=kd2,
                          relative_bounds={"link": DEFAULT_RELATIVE_BOUND}, gamma1=gamma1, gamma2=0.0,
                          derivatives="analytic", truth=truth), d)

    # ------------------------------------------------------------------ protocol
    def reset(self, t0, y, ref) -> None:
        self.__dict__.pop("_compiled", None)  # the compiled step is decided again (native, FLEXARM_NATIVE)
        self.t0 = float(t0)
        self.t_prev: float | None = None
        self.d1 = BackwardDifference(self.T, self.model.n)
        self.d2 = BackwardDifference(self.T, self.model.n)
        self._log: dict[str, np.ndarray] = {}

    def memory(self) -> np.ndarray:
        if self.mode == "digital":
            return np.concatenate([self.d1.memory(), self.d2.memory()])
        return np.zeros(0)

    def set_memory(self, z) -> None:
        if self.mode == "digital":
            n = self.model.n
            self.d1.set_memory(z[:n])
            self.d2.set_memory(z[n:2 * n])

    def internals(self):
        return self._log

    def delta(self, t: float) -> float:
        """δ(t) = γ1 e^(-γ2 (t - t0)) (γ1 itself for a constant layer γ2 = 0: the same value, unevaluated)."""
        if self.gamma2 == 0.0:
            return self.gamma1
        return self.gamma1 * np.exp(-self.gamma2 * (t - self.t0))

    # ------------------------------------------------------------------ row 1: q2d
    def _row1(self, t, ref, q1, v1):
        """(τ, K̂s, U_p1, s1, w = q2d - q1d = τ/K̂s, ξ1 = Y_d1ᵀs1) at (t, ref, q1, v1)."""
        return self._row1_rows(t, ref.q, ref.dq, ref.ddq, q1, v1)

    def _row1_rows(self, t, rq, rdq, rddq, q1, v1):
        # the sums in the order of the compiled step (dot_rows, dot_cols)
        lam = self.lam
        vr1 = rdq + lam * (rq - q1)
        ar1 = rddq + lam * (rdq - v1)
        s1 = vr1 - v1
        Y = link_regressor(self.model, q1, v1, ar1, vr1)
        d = self.delta(t)
        xi = dot_cols(Y, s1)
        rho1 = self.rho[self.i_link]
        up1 = rho1 * xi / (np.abs(xi) + d)
        tau = dot_rows(Y, self.p_bar[self.i_link] + up1) + self.kd1 * s1
        w, ks_hat = implicit_motor_offset(tau, s1, self.p_bar[self.i_ks], self.rho[self.i_ks], d)
        return tau, ks_hat, up1, s1, w, xi


    def __call__(self, t, y, ref):
        self._check_time(t)
        n, lam = self.model.n, self.lam
        q1, v1, q2, v2 = y.q1, y.v1, y.q2, y.v2
        kernel = self._kernel()
        if kernel is not None and (u := self._call_native(kernel, t, q1, v1, q2, v2, ref)) is not None:
            return u
        _, ks_hat, up1, s1, w, xi1 = self._row1(t, ref, q1, v1)
        if self.mode == "digital":
            q2d = ref.q + w
            dq2d = self.d1(q2d)
            ddq2d = self.d2(dq2d)
        else:
            a1, j1 = link_jet(self.jet_model, q1, v1, q2, v2)

            def fn(dt, q1t, v1t):
                tau_t, ks_t, *_ = self._row1_rows(t + dt, *shift(ref, dt), q1t, v1t)
                return np.concatenate([tau_t, ks_t])

            F, dF, ddF = derivatives_along(fn, q1, v1, a1, j1, h=self.fd_step)
            mt = desired_motor_trajectory(ref, F[:n], dF[:n], ddF[:n], F[n:], dF[n:], ddF[n:])
            q2d, dq2d, ddq2d = mt.q, mt.dq, mt.ddq
        d = self.delta(t)
        vr2 = dq2d + lam * (q2d - q2)
        ar2 = ddq2d + lam * (dq2d - v2)
        s2 = vr2 - v2
        xi2 = np.concatenate([ar2 * s2, vr2 * s2])                    # Y_d2ᵀ s2, Y_d2 = [diag(q̈r2), diag(q̇r2)]
        up2 = self.rho[self.i_motor] * xi2 / (np.abs(xi2) + d)
        p2 = self.p_bar[self.i_motor] + up2
        xik2 = (q2d - ref.q) * s2                                     # Y_kd2ᵀ s2
        uk2 = self.rho[self.i_ks] * xik2 / (np.abs(xik2) + d)
        u = p2[:n] * ar2 + p2[n:] * vr2 + (q2d - ref.q) * (self.p_bar[self.i_ks] + uk2) + self.kd2 * s2
        self._finish(t, d, q1, q2, ref, q2d, dq2d, ddq2d, s1, s2, ks_hat, up1, up2, uk2,
                     allow=self._allowance(d, w, s1, xi1, xi2, xik2))
        return u

    def _call_native(self, kernel, t, q1, v1, q2, v2, ref):
        """The analytic step compiled (same operations, same order as the Python path); None for a non-finite torque."""
        n, r1, h = self.model.n, kernel.r1, self.fd_step
        jmod = self.jet_model
        plant = self.truth
        own = plant.link_arm(t) is self.model.arm  # V from the kernel's M(q1) (same model)
        d = self.delta(t + 0.0)
        frame, size = native_frame(self, kernel, "robust"), self.rho.size
        buf, m = frame.buf, 14 * n + 2 * size
        np.concatenate((q1, v1, q2, v2, ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q), out=buf[:9 * n])
        frame.constants(self, 9 * n, (self.lam, self.kd1, self.kd2, jmod.stiffness, jmod.link_damping, self.rho,
                                      self.p_bar))
        buf[m:m + 3] = d, self.delta(t + h), self.delta(t + -h)
        frame.constants(self, m + 3, (plant.rotor_inertia, plant.stiffness))
        buf[-1] = 1.0 if own else 0.0
        out = kernel.robust(frame, h)  # (the frame's buffer: its views are this law's until its next call)
        if not finite_sum(out[:n]):  # the Python path reports the non-finite input (or returns the same torque)
            return None
        if frame.views is None:  # u, q2d, dq2d, ddq2d, s1, s2, K̂s, U_k2 (rows 7, 9: w, ξk2), U_p1, U_p2, V, allowance
            rows = out[:10 * n].reshape(10, n)
            frame.views = (*(rows[k] for k in (0, 1, 2, 3, 4, 5, 6, 8)), out[10 * n:10 * n + r1],
                           out[10 * n + 2 * r1:12 * n + 2 * r1], out[..., -2], out[..., -1])
        u, q2d, dq2d, ddq2d, s1, s2, ks_hat, uk2, up1, up2, V, allow = frame.views
        self._finish(t, d, q1, q2, ref, q2d, dq2d, ddq2d, s1, s2, ks_hat, up1, up2, uk2, V=V if own else None,
                     allow=allow)
        return u.copy()

    def _allowance(self, d, w, s1, xi1, xi2, xik2) -> float:
        """Σ_i ρ_i|ξ_i|δ/(|ξ_i| + δ) over the four robust pairs, each summed in order (as the compiled step)."""
        xik1 = -w * s1
        return sum(float(np.cumsum(rho * np.abs(xi) * d / (np.abs(xi) + d))[-1]) for rho, xi in (
            (self.rho[self.i_link], xi1), (self.rho[self.i_motor], xi2), (self.rho[self.i_ks], xik1),
            (self.rho[self.i_ks], xik2)))

    def _finish(self, t, d, q1, q2, ref, q2d, dq2d, ddq2d, s1, s2, ks_hat, up1, up2, uk2, *, V=None, allow):
        """The log: Lyapunov function (4.3.5) (``V``, a 0-d array, when the compiled step formed it), its allowance
        (a float, or a 0-d array) and the robust terms; the compiled step's arrays are views of the law's frame."""
        self._log = self._lyapunov(t, q1, q2, ref.q, q2d, s1, s2) if V is None else {"V": V}
        self._log.update(V_allowance=np.asarray(allow), V_allowance_max=np.array(d * self.rho_sum), Ks_hat=ks_hat,
                         U_p1=up1, U_p2=up2, U_k1=ks_hat - self.p_bar[self.i_ks], U_k2=uk2, q2d=q2d, dq2d=dq2d,
                         ddq2d=ddq2d, s1=s1, s2=s2)

    def _lyapunov(self, t, q1, q2, q1d, q2d, s1, s2) -> dict:
        plant = self.truth
        de = (q1d - q1) - (q2d - q2)  # the sums in the order of the compiled step (vdot, dot_cols)
        V = 0.5 * ((vdot(dot_cols(plant.link_arm(t).M(q1), s1), s1) + vdot(s2, plant.rotor_inertia * s2))
                   + vdot(de, plant.stiffness * de))
        return {"V": np.array(V)}


def _relative(param, fractions):
    return relative_bounds(param, fractions)
