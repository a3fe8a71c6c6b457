"""Adaptive control with link and motor feedback, thesis chapter 3 ((3.3.1)-(3.3.3), Remark 3.3.1).

Sign convention (derived; the print mixes two)
----------------------------------------------
The thesis prints e = q - q_d with q̇r = q̇d + Λe (3.2.2), which makes s = q̇r - q̇ = -ė + Λe an
*unstable* surface, and then uses +K_D s (3.3.9), the plus-signed adaptation law of Remark 3.3.1 and the
error dynamics (3.3.4), which all belong to the other convention. flexarm uses, for link and motor
alike (q = [q1; q2], q_d = [q1d; q2d]):

    e = q_d - q,   q̇r = q̇_d + Λ e,   s = q̇r - q̇ = ė + Λ e   (so ė = -Λe + s: s → 0 ⇒ e → 0).

With Y_d P = M1 q̈r + C1 q̇r + G1 + D1 q̇r + K q_d (3.2.3) the model (3.2.1) reads
M1 ṡ + C1 s + D1 s + K e = Y_d P - T, and the law

    0 = Y_d1 P̂ + K_D1 s1                                          (3.3.1), solved as (3.3.9):
        q2d = q1d + K̂s⁻¹ (Ỹ_d1 P̃̂ + K_D1 s1)
    u = Y_d2 P̂ + K_D2 s2 + ε(s2, t)(s1ᵀ K_D1 s1),  ε = s2 / (‖s2‖ + λ1 e^(-λ2 t))   (3.3.2)
    dP̂_u/dt = + M_pu⁻¹ Y_duᵀ s                                    (Remark 3.3.1)

gives M1 ṡ + C1 s = -(D1 + K_D) s - K e - [0; ε (s1ᵀK_D1 s1)] + Y_d e_p, e_p = P - P̂ (3.3.4), and for
V = ½ sᵀM1 s + ½ eᵀK e + ½ e_puᵀ M_pu e_pu (3.3.5), using sᵀ(Ṁ1 - 2C1)s = 0 and ė = s - Λe,

    V̇ = -sᵀ(K_D + D1)s - eᵀKΛe - ‖s2‖²(s1ᵀK_D1 s1)/(‖s2‖ + λ1e^(-λ2t)) + e_puᵀ(Y_duᵀ s - M_pu dP̂_u/dt)

so the *plus* sign of the adaptation law cancels the last bracket and V̇ ≤ 0 (the minus printed in (3.3.3)
makes it +2 e_puᵀY_duᵀs and diverges). Both printed minus signs of (3.3.2) (on K_D2 s2 and on the ε
term) are likewise plus signs here. eᵀKΛe = (e1 - e2)ᵀKs(Λe1 - Λe2) is ≥ 0 only if link and motor use
the same Λ, so Λ is one per-joint gain for both (the thesis's Λ = 10 I). K is only semi-definite: V
bounds s and e1 - e2, not e1 + e2.

Parameters and the known/unknown split
--------------------------------------
P = [Ks | π_b, D | Jm, Dm] of :meth:`FlexibleJointArm.parameterization`; the link part uses the
base-parameter Slotine-Li regressor (generic over any URDF). ``unknown`` names groups or parameters;
the rest is taken from ``model`` (Remark 3.3.1). For ``thesis.one_link()`` with
``unknown=("stiffness", "link")`` P_u = [Ks1, ZZ1, D1] = [Ks, J1, D1] of section 3.5.

The adaptation ODE is integrated at the sample rate by the exact integral of its zero-order-held rate
(forward Euler): P̂(k+1) = P̂(k) + T M_pu⁻¹ Y_du(k)ᵀ s(k). K̂s is kept above ``ks_floor`` × K̂s(0)
(projection; inactive in every thesis case).

q̇2d, q̈2d
---------
``derivatives="digital"``: backward differences at the sample rate (what the thesis did, 3.5); they are
zero at the first sample and need two samples to fill (V may step up there). On the flexible panda the
second difference feeding Jm q̈2d back is not stable at 1 ms (it is at 0.5 ms).
``derivatives="analytic"``: the chain rule along the link motion predicted by ``jet_model`` (default
``model``): q̈1, q⃛1 from :func:`link_jet`, Ỹ_d1, s1 and their derivatives from :func:`derivatives_along`,
the estimates' derivatives from the adaptation law itself (dπ̂ = Γ Ỹᵀs1, d²π̂ = Γ(Ẏᵀs1 + Ỹᵀṡ1)). K̂s
is adapted with s2, which contains q̇2d: the loop q̇2d ↔ dK̂s/dt is linear per joint and is solved
exactly, ẇ = (τ̇ + γ_k w² σ)/(K̂s + γ_k w²) with w = q2d - q1d; d²K̂s needs ṡ2, predicted from the motor
equation under this law (where q̈2d cancels). Note the thesis's Remark 3.3.2 glosses over the fact that
q̈1 and q⃛1 are functions of the *unknown* parameters: the analytic law is exact only with a correct
``jet_model``; with the digital one it converges to the continuous law as T → 0.
"""

from __future__ import annotations

import math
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
from flexarm.errors import ConfigError


def parameter_vector(value, names: tuple[str, ...], label: str, *, default=None, positive: bool = False,
                     allow_negative: bool = False) -> np.ndarray:
    """A per-parameter vector over ``names`` from a scalar, an (a,) array, a diagonal (a, a) matrix, or a
    mapping name -> value (unnamed entries keep ``default``). Validated: finite, >= 0 unless
    ``allow_negative``, > 0 if ``positive``."""
    a = len(names)
    if isinstance(value, Mapping):
        out = np.array(default if default is not None else np.zeros(a), dtype=float).copy()
        bad = [k for k in value if k not in names]
        if bad:
            raise ConfigError(f"{label} names {bad}, which are not among the parameters it applies to: {list(names)}")
        for k, v in value.items():
            out[names.index(k)] = float(v)
    else:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 2:
            if arr.shape != (a, a):
                raise ConfigError(f"{label} has shape {arr.shape}, expected a scalar, ({a},) or a diagonal ({a}, {a})")
            if np.any(arr - np.diag(np.diag(arr))):
                raise ConfigError(f"{label} must be diagonal when given as a matrix")
            arr = np.diag(arr).copy()
        elif arr.ndim == 0:
            arr = np.full(a, float(arr))
        if arr.shape != (a,):
            raise ConfigError(f"{label} has shape {np.shape(value)}, expected a scalar, ({a},), a diagonal "
                              f"({a}, {a}) or a mapping over {list(names)}")
        out = arr.copy()
    for name, v in zip(names, out, strict=True):
        if not np.isfinite(v) or (v <= 0 if positive else (v < 0 and not allow_negative)):
            need = "> 0" if positive else (">= 0" if not allow_negative else "finite")
            raise ConfigError(f"{label} of parameter {name!r} is {v}; it must be finite and {need}")
    return out


def unknown_indices(param, unknown, label: str = "unknown") -> np.ndarray:
    if isinstance(unknown, str):
        unknown = (unknown,)
    try:
        _, unk = param.split(tuple(unknown))
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from None
    return unk


# ----------------------------------------------------------------------------- the law
class AdaptiveController(LinkMotorLaw):
    """Adaptive law of chapter 3 with link and motor feedback (see the module docstring for the signs).

    Parameters
    ----------
    model : FlexibleJointArm
        Structure (URDF) and the *known* parameters (Remark 3.3.1); also the default initial estimate.
    sample_time : float
        Control period T [s] (adaptation integration, digital differentiation). Must match
        :func:`flexarm.simulate`'s ``sample_time`` (checked at run time).
    lam : float or (n,)
        Λ > 0 [1/s], one per joint for link and motor (thesis 3.5: 10).
    kd1, kd2 : float or (n,)
        K_D1, K_D2 > 0 [N m s/rad] (thesis 3.5: K_D = 40 I).
    unknown : iterable of str
        Groups ('stiffness', 'link', 'motor') or parameter names ('Ks1', 'ZZ1', 'D1', ...) estimated.
    adaptation_gain : scalar, (a,), diagonal (a, a) or mapping name -> gain
        M_pu⁻¹ (the thesis's M, M_p, M_u⁻¹, M_pu⁻¹ are this one matrix), >= 0; 0 switches adaptation
        off for that parameter (experiments 3.1, 3.2). Thesis 3.5: diag(0.5, 0.3, 0.3) for [Ks, J1, D1].
    initial_estimate : (a,) or mapping name -> value, optional
        P̂_u(0) (thesis 3.2/3.3: Ks1 = 25000, ZZ1 = 0, D1 = 0); default the model's values. K̂s(0) > 0.
    lambda1, lambda2 : float, optional
        λ1 > 0, λ2 >= 0 of the ε(s2, t)(s1ᵀK_D1 s1) term; ``lambda1=None`` (default) leaves it out
        (Remark 3.3.3).
    derivatives : "digital" or "analytic"
        How q̇2d and q̈2d are obtained (module docstring).
    jet_model : FlexibleJointArm, optional
        Model predicting q̈1, q⃛1 (and the spring torque) in the analytic mode; default ``model``.
    truth : FlexibleJointArm, optional
        The plant, used **only** to evaluate the Lyapunov function (3.3.5) for the log; without it
        ``V`` is evaluated with ``model`` in place of the plant and without the e_p term.
    ks_floor : float
        K̂s is projected onto [ks_floor K̂s(0), ∞), 0 < ks_floor < 1.
    native : bool
        Run the analytic mode's step compiled (``flexarm.control._native_laws``, bitwise the same
        results) when the kernel is available; False forces the Python path (the reference), as does
        ``FLEXARM_NATIVE=0``.

    Notes
    -----
    Logged internals: ``V`` (3.3.5) and its parts ``V_s``, ``V_e``, ``V_p``; ``P_hat`` (the unknown
    entries, names in ``unknown_names``), ``Ks_hat``, ``q2d``, ``dq2d``, ``ddq2d``, ``s1``, ``s2``.
    """

    def __init__(self, model, *, sample_time: float, lam=10.0, kd1=40.0, kd2=40.0,
                 unknown=("stiffness", "link"), adaptation_gain=0.0, initial_estimate=None,
                 lambda1: float | None = None, lambda2: float = 0.0, derivatives: str = "digital",
                 jet_model=None, truth=None, ks_floor: float = 0.05, native: bool = True):
        self.native = bool(native)
        self._setup(model, sample_time=sample_time, lam=lam, kd1=kd1, kd2=kd2, derivatives=derivatives,
                    jet_model=jet_model, truth=truth)
        if lambda1 is not None:
            if not (np.isfinite(lambda1) and lambda1 > 0):
                raise ConfigError(f"lambda1 must be finite and > 0, got {lambda1}")
            if not (np.isfinite(lambda2) and lambda2 >= 0):
                raise ConfigError(f"lambda2 must be finite and >= 0, got {lambda2}")
        self.lambda1, self.lambda2 = lambda1, float(lambda2)
        if not 0 < ks_floor < 1:
            raise ConfigError(f"ks_floor must lie in (0, 1), got {ks_floor}")

        self.param = model.parameterization()
        n, size = model.n, self.param.size
        self.unk = unknown_indices(self.param, unknown)
        self.unknown_names = tuple(self.param.names[i] for i in self.unk)
        groups = np.array(self.param.groups)
        self.i_ks = np.flatnonzero(groups == "stiffness")
        self.i_link = np.flatnonzero(groups == "link")
        self.i_motor = np.flatnonzero(groups == "motor")
        g_u = parameter_vector(adaptation_gain, self.unknown_names, "adaptation_gain")
        self.gain_full = np.zeros(size)
        self.gain_full[self.unk] = g_u
        p0 = self.param.values.copy()
        if initial_estimate is not None:
            p0[self.unk] = parameter_vector(initial_estimate, self.unknown_names, "initial_estimate",
                                            default=p0[self.unk], allow_negative=True)
        if np.any(p0[self.i_ks] <= 0):
            raise ConfigError(f"the initial stiffness estimate must be > 0, got {p0[self.i_ks]}")
        self.p_init = p0
        self.ks_min = ks_floor * p0[self.i_ks]
        if self.mode == "analytic" and np.any(p0[self.i_motor][:n] <= 0):
            raise ConfigError("the analytic mode needs a positive rotor inertia estimate (it predicts ṡ2)")
        # truth side of V (3.3.5): true P for e_p, only entries with a positive gain carry a V_p term
        self.p_true = None if truth is None else self.param.values_of(truth)
        self.reset(0.0, None, None)

    @classmethod
    def default(cls, model, *, sample_time: float, reference, bandwidth: float | None = None,
                truth=None) -> AdaptiveController:
        """The chapter 3 law designed from the model, the sample time and the reference.

        Gains per joint from :func:`flexarm.control.defaults.joint_design` (sampling limit only: the law
        models the springs): Λ_i = ω_i and K_D1,i = M_app,i ω_i with M_app,i = 1/max (M⁻¹)_ii the
        *apparent* link inertia along the reference (``JointDesign.apparent_inertia``). The s1 loop
        M ṡ1 = -K_D1 s1 runs at the eigenvalues of M⁻¹K_D1: with K_D1 = diag(M_ii) Λ a joint strongly
        coupled to its neighbours (M_ii (M⁻¹)_ii ≈ 20 on the xArm7's joint1/joint3, 6 on the iiwa's
        joint2/joint4) gets a rate many times ω_i, and since the law's analytic jet feeds K_D1 through the
        spring (q2d ∋ K_D1 s1/Ks and its derivatives) that fast link loop excites the drive's free mode,
        which a 2 ms hold leaves close to Nyquist, at every bandwidth the retune tries. With M_app the
        diagonal of M⁻¹K_D1 is Λ exactly (on a decoupled joint M_app = M_ii: both link error poles at
        -ω_i, K_p = M ω², K_v = 2 M ω). K_D2,i = Jm_i ω_m,i with
        ω_m of :func:`flexarm.control.defaults.motor_loop_rate` (a faster motor loop, inside its sampled
        limit (Λ + ω_m) T ≤ 1/2). Structural choices that survive sampling: ``derivatives="analytic"`` (the
        digital second difference feeds Jm q̈2d back at 1/T² and is unstable at 1 ms on a 7-DOF arm),
        the link parameters [π_b, D] unknown, the initial estimate the model's (physically consistent),
        the ε term off (Remark 3.3.3), and the adaptation gain M_pu⁻¹ per parameter
        Γ_j = mean(K_D1) / (t_f ⟨|Y_j|²⟩): the linearised parameter error decays over about the
        reference's duration t_f (⟨|Y_j|²⟩ the squared RMS of the regressor column along the reference,
        floored at 1e-3 of the largest so that weakly excited columns do not get huge gains).

        Parameters
        ----------
        model : FlexibleJointArm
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
        y2 = regressor_scale(model, reference) ** 2
        y2 = np.maximum(y2, 1e-3 * y2.max())
        rate = float(np.mean(kd1)) / (float(reference.duration) * y2)
        param = model.parameterization()
        link = [name for name, g in zip(param.names, param.groups, strict=True) if g == "link"]
        return attach(cls(model, sample_time=sample_time, lam=lam, kd1=kd1, kd2=kd2, unknown=("link",),
                          adaptation_gain=dict(zip(link, rate, strict=True)), derivatives="analytic", truth=truth), d)

    def frozen(self) -> AdaptiveController:
        """A copy of this law whose estimates are held (adaptation gain 0, P̂ stays at P̂(0)): the
        certainty-equivalence loop that :func:`flexarm.analysis.checked_law` linearises."""
        import copy

        law = copy.copy(self)
        law.gain_full = np.zeros_like(self.gain_full)
        law.reset(0.0, None, None)
        return law

    # ------------------------------------------------------------------ protocol
    def reset(self, t0, y, ref) -> None:
        self.__dict__.pop("_compiled", None)  # the compiled step is decided again (native, FLEXARM_NATIVE)
        self.t0 = float(t0)
        self.t_prev: float | None = None
        self.p_hat = self.p_init.copy()
        self.d1 = BackwardDifference(self.T, self.model.n)
        self.d2 = BackwardDifference(self.T, self.model.n)
        self._log: dict[str, np.ndarray] = {}

    def memory(self) -> np.ndarray:
        parts = [self.p_hat[self.unk]]
        if self.mode == "digital":
            parts += [self.d1.memory(), self.d2.memory()]
        return np.concatenate(parts)

    def set_memory(self, z) -> None:
        z = np.asarray(z, dtype=float)
        a, n = self.unk.size, self.model.n
        self.p_hat[self.unk] = z[:a]
        if self.mode == "digital":
            self.d1.set_memory(z[a:a + n])
            self.d2.set_memory(z[a + n:a + 2 * n])

    def internals(self):
        return self._log

    # ------------------------------------------------------------------ pieces
    def _eps_den(self, t: float) -> float:
        """λ1 e^(-λ2 (t - t0)) of ε(s2, t) (3.3.2), or -1 when the ε term is off."""
        if self.lambda1 is None:
            return -1.0
        return float(self.lambda1 * np.exp(-self.lambda2 * (t - self.t0)))

    def _eps_term(self, t: float, s1, s2) -> np.ndarray:
        """ε(s2, t)(s1ᵀK_D1 s1) of (3.3.2): ‖s2‖ and s1ᵀK_D1 s1 summed in order (as the compiled step)."""
        if self.lambda1 is None:
            return np.zeros_like(s2)
        norm = math.sqrt(float(np.cumsum(s2 * s2)[-1]))
        return s2 / (norm + self._eps_den(t)) * float(np.cumsum(s1 * (self.kd1 * s1))[-1])

    def _link_terms(self, ref, q1, v1):
        """(Ỹ_d1 (n, r1), s1) at (ref, q1, v1): Ỹ_d1 = [Y_b(q1, q̇1, q̈r1, q̇r1) | diag(q̇r1)]."""
        return self._link_terms_rows(ref.q, ref.dq, ref.ddq, q1, v1)

    def _link_terms_rows(self, rq, rdq, rddq, q1, v1):
        vr1 = rdq + self.lam * (rq - q1)
        ar1 = rddq + self.lam * (rdq - v1)
        return link_regressor(self.model, q1, v1, ar1, vr1), vr1 - v1


    # ------------------------------------------------------------------ the law
    def __call__(self, t, y, ref):
        self._check_time(t)
        n, lam = self.model.n, self.lam
        q1, v1, q2, v2 = y.q1, y.v1, y.q2, y.v2
        p = self.p_hat
        if (kernel := self._kernel()) is not None:  # the analytic step compiled (same operations, same order)
            jmod, plant = self.jet_model, self.truth
            own = plant.link_arm(t) is self.model.arm  # V_s, V_e from the kernel's M(q1) (same model)
            frame, m = native_frame(self, kernel, "adaptive"), 9 * n + p.size
            buf = frame.buf
            np.concatenate((q1, v1, q2, v2, ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q, p), out=buf[:m])
            frame.constants(self, m, (self.gain_full, lam, self.kd1, self.kd2, jmod.stiffness, jmod.link_damping,
                                      plant.rotor_inertia, plant.stiffness, self.ks_min, self.T))
            buf[-1] = 1.0 if own else 0.0
            out = kernel.adaptive(frame, self._eps_den(t))  # (the frame's buffer: this law's until its next call)
            if finite_sum(out[:n]):  # else the Python path reports the non-finite input (or returns the same)
                if frame.views is None:  # u, q2d, dq2d, ddq2d, s1, s2, the next P̂, V_s, V_e
                    end = 6 * n + p.size + n * kernel.r1
                    frame.views = (*out[:6 * n].reshape(6, n), out[end:end + p.size], out[..., -2], out[..., -1])
                u, q2d, dq2d, ddq2d, s1, s2, p_next, Vs, Ve = frame.views
                self._log = self._lyapunov(t, q1, q2, ref.q, q2d, s1, s2, parts=(Vs, Ve) if own else None)
                self._log.update(P_hat=p[self.unk], Ks_hat=p[self.i_ks], q2d=q2d, dq2d=dq2d,  # (index arrays: copies)
                                 ddq2d=ddq2d, s1=s1, s2=s2)
                self.p_hat = p_next.copy()  # P̂ + T Γ rate, K̂s projected
                return u.copy()
        ks, pl = p[self.i_ks], p[self.i_link]
        jm, dm = p[self.i_motor][:n], p[self.i_motor][n:]
        gk, gl = self.gain_full[self.i_ks], self.gain_full[self.i_link]

        if self.mode == "digital":
            Y, s1 = self._link_terms(ref, q1, v1)
            tau = Y @ pl + self.kd1 * s1
            q2d = ref.q + tau / ks
            dq2d = self.d1(q2d)
            ddq2d = self.d2(dq2d)
            s2 = dq2d + lam * (q2d - q2) - v2
            E = self._eps_term(t, s1, s2)
        else:
            # the sums in the order of the compiled step (dot_rows, dot_cols; the reference shifted by shift)
            jmod = self.jet_model
            a1, j1 = link_jet(jmod, q1, v1, q2, v2)
            r1 = pl.size

            def fn(dt, q1t, v1t):
                Yt, s1t = self._link_terms_rows(*shift(ref, dt), q1t, v1t)
                return np.concatenate([Yt.ravel(), s1t])

            F, dF, ddF = derivatives_along(fn, q1, v1, a1, j1)
            Y_size = n * r1
            Y, dY, ddY = (f[:Y_size].reshape(n, r1) for f in (F, dF, ddF))
            s1, ds1, dds1 = F[Y_size:], dF[Y_size:], ddF[Y_size:]
            dpl = gl * dot_cols(Y, s1)
            ddpl = gl * (dot_cols(dY, s1) + dot_cols(Y, ds1))
            tau = dot_rows(Y, pl) + self.kd1 * s1
            dtau = dot_rows(dY, pl) + dot_rows(Y, dpl) + self.kd1 * ds1
            ddtau = dot_rows(ddY, pl) + dot_rows(2 * dY, dpl) + dot_rows(Y, ddpl) + self.kd1 * dds1
            w = tau / ks
            sigma = s1 - ref.dq - lam * (ref.q + w - q2) + v2        # s1 - s2 = sigma - ẇ
            dw = (dtau + gk * w**2 * sigma) / (ks + gk * w**2)
            dks = -gk * w * (sigma - dw)                               # dK̂s = Γk (q1d - q2d)(s1 - s2)
            s2 = ref.dq + dw + lam * (ref.q + w - q2) - v2
            E = self._eps_term(t, s1, s2)
            ds2 = (-(dm + self.kd2) * s2 - E - ks * w + jmod.stiffness * (q2 - q1)) / jm
            ddks = -gk * (dw * (s1 - s2) + w * (ds1 - ds2))
            mt = desired_motor_trajectory(ref, tau, dtau, ddtau, ks, dks, ddks)
            q2d, dq2d, ddq2d = mt.q, mt.dq, mt.ddq

        vr2 = dq2d + lam * (q2d - q2)
        ar2 = ddq2d + lam * (dq2d - v2)
        u = jm * ar2 + dm * vr2 + ks * (q2d - ref.q) + self.kd2 * s2 + E

        # Y_dᵀ s of (3.2.3), stacked [stiffness | link | motor]
        # (elementwise forms of stiffness_regressor(q1d, q2d)ᵀ(s1 - s2) and motor_regressor(vr2, ar2)ᵀ s2;
        # tests check the stack against FlexibleJointArm.mixed_regressor via desired_regressor())
        rate = np.concatenate([(ref.q - q2d) * (s1 - s2), dot_cols(Y, s1), ar2 * s2, vr2 * s2])
        self._log = self._lyapunov(t, q1, q2, ref.q, q2d, s1, s2)
        self._log.update(P_hat=p[self.unk].copy(), Ks_hat=ks.copy(), q2d=q2d, dq2d=dq2d, ddq2d=ddq2d, s1=s1, s2=s2)
        # adaptation: exact integral of the held rate over one sample (forward Euler), K̂s projected
        self.p_hat = p + self.T * self.gain_full * rate
        self.p_hat[self.i_ks] = np.maximum(self.p_hat[self.i_ks], self.ks_min)
        return u

    # ------------------------------------------------------------------ Lyapunov function (3.3.5)
    def _lyapunov(self, t, q1, q2, q1d, q2d, s1, s2, parts=None) -> dict:
        """V (3.3.5) and its parts; ``parts`` = (V_s, V_e), 0-d arrays, when the compiled step formed them (same
        sums)."""
        plant = self.truth
        if parts is None:  # the sums in the order of the compiled step (vdot, dot_cols)
            Ks = plant.stiffness
            de = (q1d - q1) - (q2d - q2)                              # e1 - e2: eᵀKe = (e1-e2)ᵀKs(e1-e2)
            Vs = 0.5 * (vdot(dot_cols(plant.link_arm(t).M(q1), s1), s1) + vdot(s2, plant.rotor_inertia * s2))
            Ve = 0.5 * vdot(de, Ks * de)
        else:
            Vs, Ve = float(parts[0]), float(parts[1])
        Vp = 0.0
        if self.p_true is not None:
            g = self.gain_full[self.unk]
            ep = (self.p_true - self.p_hat)[self.unk]
            on = g > 0
            Vp = 0.5 * float(np.sum(ep[on] ** 2 / g[on]))
        if parts is not None:
            return {"V": np.array(Vs + Ve + Vp), "V_s": parts[0], "V_e": parts[1], "V_p": np.array(Vp)}
        return {"V": np.array(Vs + Ve + Vp), "V_s": np.array(Vs), "V_e": np.array(Ve), "V_p": np.array(Vp)}

    def desired_regressor(self, t, y, ref):
        """The stacked Y_d (2n, size) of (3.2.3) that the law used at its last call (for checks):
        built from the logged q2d, q̇2d, q̈2d with :meth:`FlexibleJointArm.mixed_regressor`."""
        lg = self._log
        q1, v1, q2, v2 = y.q1, y.v1, y.q2, y.v2
        vr1 = ref.dq + self.lam * (ref.q - q1)
        ar1 = ref.ddq + self.lam * (ref.dq - v1)
        vr2 = lg["dq2d"] + self.lam * (lg["q2d"] - q2)
        ar2 = lg["ddq2d"] + self.lam * (lg["dq2d"] - v2)
        return self.model.mixed_regressor(np.concatenate([q1, q2]), np.concatenate([v1, v2]),
                                          np.concatenate([ar1, ar2]), np.concatenate([vr1, vr2]),
                                          np.concatenate([ref.q, lg["q2d"]]))
