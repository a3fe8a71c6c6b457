"""Chapter 6: H2 and nonlinear H∞ control of rigid arms (6.2, 6.3) and of arms with flexible joints (6.4).

Conventions (chapter 6): e = q1 - q1d, e_l = (e, ė) position first (see :mod:`.hinf_design`: (6.2.10) prints
the opposite order, T0 and Q need this one), K = T22⁻¹T21, s = ė + K e = T22⁻¹ T2 e_l. The design (T21,
T22, S from γ, R, Q) is :func:`flexarm.control.hinf_design.hinf_design`.

=========================  ===================================================================  ============
law                        what                                                                 measures
=========================  ===================================================================  ============
``RigidH2``                (6.2.12) + (6.2.19): exact computed-torque part at the measured state  q1, v1
``RigidHinf``              (6.3.12) + (6.3.19): nominal part along the reference, M0(q1d) ...     q1, v1
``FlexibleHinf``           (6.4.3) q2d, (6.4.6) link+motor law or (6.4.13) motor-only law,      q1, v1, q2, v2
                           robust terms (6.4.7) in 6.5's component-wise form                    | q2, v2
=========================  ===================================================================  ============

Rigid laws (the rigid limit Ks → ∞ of a FlexibleJointArm, or any RigidArm): with U = -R⁻¹ T2 e_l and
τ2 = T22⁻¹ U,

    τ = M(q̈1d - K ė) + C(q̇1d - K e) + G + D q̇ + τ2,

with M, C, G at the measured (q1, q̇1) and D q̇1 for H2 (6.2.12), at the reference (q1d, q̇1d) and D0 q̇1d
for H∞ (6.3.12). The thesis writes T22⁻¹ M T21 ė; flexarm writes M T22⁻¹T21 ė = M K ė, which is the same
for the thesis's T22 = t22·I and keeps M ṡ + C s = τ2 + (disturbance) exact for any diagonal T22. A
FlexibleJointArm model enters with the rigid-limit matrices M + Jm and D + Dm of (2.2.7).

Flexible joints (6.4): q2d = q1d + Ks0⁻¹ τ_ff with τ_ff = M0(q1d) q̈1d + C0(q1d, q̇1d) q̇1d + D0 q̇1d + G0(q1d)
(6.4.3), differentiated twice along the reference (needs q1d⁽⁴⁾) by
:func:`~flexarm.control._common.derivatives_along` and :func:`~flexarm.control._common.desired_motor_trajectory`.
e_m = (q2 - q2d, q̇2 - q̇2d), s_m = e_m2 + K e_m1, q̇_rm = q̇2d - K e_m1, q̈_rm = q̈2d - K e_m2 (the printed
q̇_rm lacks its dot) and

    u = Jm0 q̈_rm + Dm0 q̇_rm + Ks0 (q2d - q1d) - K_p s_m - W ε - t_m - t_k,

where ε = e_l (6.4.6, link information) or ε = e_m (6.4.13, motor only), and W ε is the feedback part of
(6.4.4), T22⁻¹(M0 T21 ε2 + C0 T21 ε1 + R⁻¹ T2 ε) (the printed W pairs the R⁻¹ terms with the wrong
entries; flexarm again writes M0 K, C0 K). Robust terms, 6.5's component-wise form with regressors
Y_d2 = [diag(q̈_rm), diag(q̇_rm)] and Y_kd2 = diag(q2d - q1d) (sign of 6.5, not the diag(q1 - q2) of 6.4):
η = Yᵀ s_m, t = Y (ρ̄ ⊙ sgn η), i.e. per joint j  t_j = (ρ̄_Jj |q̈_rm,j| + ρ̄_Dj |q̇_rm,j| + ρ̄_Kj |q2d - q1d|_j)
· sgn(s_m,j). (Printed (6.4.7) divides by the norm of a vector of the regressor's size: not a torque.)
``robust="sign"`` is that literal discontinuous form; ``robust="boundary"`` (the examples' choice) replaces
sgn(s_m,j) by sat(s_m,j/φ_j): under a zero-order hold the literal switch chatters at the sample rate with
an amplitude of the whole bound (~10-30 N m here), the boundary layer trades it for a bounded error of
order φ in s_m; ``robust="none"`` drops both terms.

Compiled: each law's sample runs one call of the law kernel (``_native_laws``, ``native=True``), and in
``simulate`` / ``simulate_batch`` the whole rollout runs as the simulator's compiled kernel (``compiled``:
``rigid_hinf``, ``flexible_hinf``, the logged signals written in C) when the law's model is the plant's own.
Both do the Python path's operations in the same order (``_hinf_steps.hpp``): the same bits
(tests/test_native_laws.py, tests/test_compiled_laws.py).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from flexarm.control import _native_laws
from flexarm.control._common import (
    _UNDECIDED,
    Law,
    derivatives_along,
    desired_motor_trajectory,
    dot_rows,
    finite_sum,
    gain,
    native_frame,
    without_kernel,
)
from flexarm.control.hinf_design import HinfDesign
from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError
from flexarm.flexjoint.model import FlexibleJointArm
from flexarm.protocols import CompiledLaw
from flexarm.signals import Measurement

ROBUST_FORMS = ("boundary", "sign", "none")
#: Where :class:`FlexibleHinf` evaluates G0: along the reference only (as printed) or also at its link estimate.
GRAVITY_FORMS = ("reference", "estimate")
# the codes of the compiled step (_laws.cpp fl_hinf)
_FEEDBACK = ("link", "motor")
_ROBUST_CODES = ("none", "sign", "boundary")


def _check_design(design, n: int) -> HinfDesign:
    if not isinstance(design, HinfDesign):
        raise ConfigError(f"design must be a HinfDesign (from hinf_design/h2_design), got {type(design).__name__}")
    if design.n != n:
        raise ConfigError(f"design is for {design.n} joints, the model has {n}")
    return design


class _LinkHinf:
    """The link-side pieces shared by all chapter-6 laws: K, the feedback gains, W ε."""

    def __init__(self, design: HinfDesign):
        self.design = design
        self.K = design.K
        T22inv_Rinv = np.linalg.solve(design.T22, design.Rinv)
        self.Ge = T22inv_Rinv @ design.T21  # T22⁻¹ R⁻¹ T21
        self.Gv = T22inv_Rinv @ design.T22  # T22⁻¹ R⁻¹ T22

    def tau2(self, e, de) -> np.ndarray:
        """τ2 = T22⁻¹ U, U = -R⁻¹ T2 e_l (6.3.19) (the products summed in order, as the compiled steps)."""
        return -(dot_rows(self.Ge, e) + dot_rows(self.Gv, de))

    def W(self, M0, C0, e, de) -> np.ndarray:
        """W ε of (6.4.4) (corrected pairing): M0 K ε2 + C0 K ε1 + T22⁻¹R⁻¹T2 ε (each product summed left to
        right, :func:`~flexarm.control._common.dot_rows`, the order of the compiled step)."""
        K = self.K
        return dot_rows(M0, dot_rows(K, de)) + dot_rows(C0, dot_rows(K, e)) + dot_rows(self.Ge, e) \
            + dot_rows(self.Gv, de)


def rigid_weights(design) -> tuple[np.ndarray, np.ndarray]:
    """(R (n,), Q (2n,)) of chapter 6 scaled to the arm from a ``JointDesign`` (what
    :func:`~flexarm.control.defaults.joint_design` returns).

    With diagonal R and Q = diag(β1, β2) the design of (6.2.18)/(6.3.18) gives K = T22⁻¹T21 = √(β1/β2) and
    τ2 = -T22⁻¹R⁻¹T2 e_l = -R⁻¹ s (any γ), so the rigid closed loop is J ṡ = -R⁻¹ s, ė = -K e + s. The
    choice K_i = ω_i, R⁻¹_i = J_i ω_i puts both poles at -ω_i (ζ = 1: K_p = J ω², K_v = 2 J ω as for the
    PD laws); β2_i = R⁻¹_i and β1_i = ω_i² β2_i fix the storage function's scale.
    """
    rinv = design.inertia * design.omega
    return 1.0 / rinv, np.concatenate([design.omega**2 * rinv, rinv])


def _rigid_default(model, sample_time, reference, bandwidth, gamma_factor):
    """(JointDesign, HinfDesign) of the rigid laws' default: :func:`rigid_link_gains` on a
    FlexibleJointArm (``omega`` = the s-loop rate R⁻¹_i/J_i, the knob ``bandwidth`` scales K and R⁻¹
    together), the ζ = 1 weights of :func:`rigid_weights` on a RigidArm."""
    from dataclasses import replace

    from flexarm.control.defaults import joint_design
    from flexarm.control.hinf_design import hinf_design

    d = joint_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth,
                     flexible_aware=False, link_feedback=True)
    if isinstance(model, FlexibleJointArm):
        K, rinv = rigid_link_gains(model, d, reference)
        rate = rinv / d.inertia
        derived = float(rate.max())
        if bandwidth is not None:
            r = float(bandwidth) / derived
            K, rinv, rate = r * K, r * rinv, r * rate
        d = replace(d, omega=rate, derived=derived)
        R, Q = 1.0 / rinv, np.concatenate([K**2 * rinv, rinv])
    else:
        R, Q = rigid_weights(d)
    gamma = math.inf if gamma_factor is None else gamma_factor * math.sqrt(R.max())
    return d, hinf_design(gamma, np.diag(R), np.diag(Q))


#: s-loop rates p_i = R⁻¹_i / J_i [rad/s] searched by :func:`rigid_link_gains` (geometric).
RIGID_RATE_RANGE = (0.5, 60.0)
RIGID_RATE_POINTS = 40
#: Ratios c = K_i / p_i searched by :func:`rigid_link_gains` (c = 1: both rigid poles at -p_i, ζ = 1).
RIGID_RATIO_GRID = (0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 0.7, 1.0)


def rigid_link_radius(M, Jm, Ks, Dm, kappa, K, rinv, T, *, link_damping=0.0):
    """Spectral radius of one joint's one-period map (:func:`joint_loop_map`) under the rigid laws'
    default structure (6.2.12)/(6.3.12) at the measured state, (6.2.19)/(6.3.19) with diagonal weights.

    On one joint with inertia J = M + Jm the law reads τ = -J K ė - R⁻¹ (ė + K e) + (D + Dm) q̇1 + G(q1):
    a link PD of velocity gain k_v = J K + R⁻¹ and stiffness k_p = R⁻¹ K (rigid poles -K and -R⁻¹/J), the
    damping compensated at the *link* velocity and the gravity at the link angle (its stiffness κ cancels
    the plant's, statically exact). Held over T on the motor of the flexible joint (link M on Ks, rotor Jm,
    Dm, link damping D): u = -(k_p + κ) q1 - (k_v - D - Dm) q̇1.

    Parameters
    ----------
    M, Jm : float
        Link inertia M_ii and rotor inertia Jm_i [kg m²]; the law's J = M + Jm.
    Ks : float
        Joint stiffness [N m/rad].
    Dm : float
        Motor damping [N m s/rad].
    kappa : float
        Gravity stiffness κ [N m/rad] (> 0 destabilising), compensated by the law.
    K : float or array
        Sliding-surface slope [rad/s] (the slow pole).
    rinv : float or array, same shape as K
        R⁻¹ [N m s/rad] (s-loop pole R⁻¹/J).
    T : float
        Sample time [s].
    link_damping : float
        Link damping D [N m s/rad].

    Returns
    -------
    float or array
        The spectral radius (one per (K, R⁻¹) pair)."""
    Phi, Gam = joint_loop_map(M, Jm, Ks, Dm, kappa, T, link_damping=link_damping)
    K, rinv = np.broadcast_arrays(np.asarray(K, dtype=float), np.asarray(rinv, dtype=float))
    F = np.zeros((*K.shape, 4))
    F[..., 0] = rinv * K + kappa
    F[..., 1] = (M + Jm) * K + rinv - link_damping - Dm
    closed = Phi - Gam[:, None] * F[..., None, :]
    rho = np.abs(np.linalg.eigvals(closed)).max(axis=-1)
    return float(rho) if rho.ndim == 0 else rho


def rigid_link_gains(model: FlexibleJointArm, design, reference) -> tuple[np.ndarray, np.ndarray]:
    """(K, R⁻¹) (n,) of the rigid laws' default on a flexible-joint model, joint by joint.

    The rigid laws feed the *link* motion back, through the spring, to the motor. Derivation (one joint,
    :func:`rigid_link_radius`; link damping D = 0 for brevity): with the law's damping compensation the
    loop's characteristic polynomial is

        M Jm s⁴ + M Dm s³ + Ks (M + Jm) s² + Ks k_v s + Ks k_p,     k_v = J K + R⁻¹, k_p = R⁻¹ K,

    and Routh's a3 a2 > a4 a1 gives k_v < Dm (M + Jm)/Jm (generally k_v < J (Dm/Jm + D/M)): the rigid
    poles' sum k_v/J = K + R⁻¹/J stays below the drive's Dm/Jm (2 ζ_m √(Ks/Jm) for catalogue drives,
    20-40 rad/s), the same on a heavy shoulder and a light wrist. The weights of the print tie the poles
    (:func:`rigid_weights`, K = ω, R⁻¹ = J ω: k_p = k_v²/(4J)) and :func:`flexarm.control.defaults.joint_design`'s
    link-feedback limit scales them with M/Jm: a wrist link of 0.5 g cm² on a 300 g cm² rotor got ω = 0.1
    rad/s, a slow pole below the check's margin (1/(10 t_f)), and every retune made it slower.

    Here the two poles are placed apart per joint, on the sampled model: over s-loop rates p = R⁻¹/J
    (:data:`RIGID_RATE_RANGE`, geometric) and ratios c = K/p (:data:`RIGID_RATIO_GRID`, K the slow pole
    e ← -K e on the surface s = 0), among the pairs inside the Routh bound for every inertia the joint shows
    along the reference (M ∈ {min M_ii, max M_ii, the apparent 1/max (M⁻¹)_ii}, the law's J = M + Jm),
    the pair with the smallest worst one-period radius (:func:`rigid_link_radius`, gravity stiffness ±κ_i,
    κ_i = max |∂G_ii/∂q_i| along the reference) wins. The sampled radius weighs the slow pole (e^{-K T})
    against the spring mode the link-velocity feedback drives (it aliases above Nyquist on light wrists:
    their window of k_v sits just below the Routh bound).

    Parameters
    ----------
    model : FlexibleJointArm
        The model the law is designed from (M(q), Jm, Ks, Dm, D, G).
    design : JointDesign
        :func:`flexarm.control.defaults.joint_design` (``link_feedback=True``): J_i, M_ii, T.
    reference : Reference
        The inertias and gravity stiffnesses are taken along it.

    Returns
    -------
    (K [rad/s], R⁻¹ [N m s/rad]) : ((n,), (n,))

    Raises
    ------
    ConfigError
        A joint with no pair inside the Routh bound whose sampled one-joint loop is stable.
    """
    from flexarm.control.defaults import reference_configurations

    arm = model.arm
    qs = reference_configurations(reference)
    Ms = [arm.M(q) for q in qs]
    inertias = np.array([np.diag(m) for m in Ms])
    M_app = 1.0 / np.max([np.diag(np.linalg.inv(m)) for m in Ms], axis=0)
    kappa = np.max([np.abs(np.diag(arm.gravity_derivative(q))) for q in qs], axis=0)
    Jm, Ks = np.asarray(model.rotor_inertia, dtype=float), np.asarray(model.stiffness, dtype=float)
    Dm, D = np.asarray(model.motor_damping, dtype=float), np.asarray(model.link_damping, dtype=float)
    T = design.sample_time
    p, c = np.meshgrid(np.geomspace(*RIGID_RATE_RANGE, RIGID_RATE_POINTS), np.asarray(RIGID_RATIO_GRID),
                       indexing="ij")
    K, rinv = np.empty(model.n), np.empty(model.n)
    for i in range(model.n):
        Kc, Rc = c * p, design.inertia[i] * p
        worst = np.zeros(p.shape)
        for M in {float(inertias[:, i].min()), float(inertias[:, i].max()), float(M_app[i])}:
            M = max(M, 1e-9 * float(Jm[i]))
            routh = (M + Jm[i]) * (Dm[i] / Jm[i] + D[i] / M)
            worst = np.where((M + Jm[i]) * Kc + Rc < routh, worst, np.inf)
            for k in (kappa[i], -kappa[i]):
                worst = np.maximum(worst, rigid_link_radius(M, Jm[i], Ks[i], Dm[i], k, Kc, Rc, T,
                                                            link_damping=D[i]))
        j = np.unravel_index(int(np.argmin(worst)), worst.shape)
        if not worst[j] < 1.0:
            raise ConfigError(f"rigid_link_gains: no link-feedback gains keep joint {arm.joint_names[i]!r} alone "
                              f"stable at T = {T * 1e3:.4g} ms inside the Routh bound (its drive: M = "
                              f"{inertias[:, i].max():.4g}, Jm = {Jm[i]:.4g} kg m², Ks = {Ks[i]:.4g} N m/rad, Dm = "
                              f"{Dm[i]:.4g} N m s/rad); use a law that measures the motors")
        K[i], rinv[i] = Kc[j], Rc[j]
    return K, rinv


#: γ of the default H∞ designs, as a multiple of the smallest attainable √λmax(R).
GAMMA_FACTOR = 2.0


class RigidHinf(Law):
    """H∞ law (6.3.12) + (6.3.19) for a rigid arm (nominal model, evaluated along the reference).

    Parameters
    ----------
    model : RigidArm or FlexibleJointArm
        Nominal model (a FlexibleJointArm enters by its rigid limit M + Jm, D + Dm).
    design : HinfDesign
        From :func:`~flexarm.control.hinf_design.hinf_design`.
    evaluate_at : "reference" or "measured"
        Where M0, C0, G0 are evaluated: (6.3.12) uses (q1d, q̇1d) (default); "measured" uses (q1, q̇1),
        the (6.2.12) structure (then the damping term is D q̇1).
    native : bool
        Run the law's step compiled (``flexarm.control._native_laws``, bitwise the same results) when the
        kernel is available; False forces the Python path (the reference), as does ``FLEXARM_NATIVE=0``.
    """

    measures = frozenset({"q1", "v1"})

    def __init__(self, model, design: HinfDesign, *, evaluate_at: str = "reference", native: bool = True):
        self.native = bool(native)
        if evaluate_at not in ("reference", "measured"):
            raise ConfigError(f"evaluate_at must be 'reference' or 'measured', got {evaluate_at!r}")
        if isinstance(model, FlexibleJointArm):
            self.arm = model.arm
            self.J_add = np.diag(model.rotor_inertia)
            self.D = model.link_damping + model.motor_damping
        elif isinstance(model, RigidArm):
            self.arm, self.J_add, self.D = model, np.zeros((model.n, model.n)), model.damping.copy()
        else:
            raise ConfigError(f"model must be a RigidArm or FlexibleJointArm, got {type(model).__name__}")
        self.n = self.arm.n
        self.design = _check_design(design, self.n)
        self.link = _LinkHinf(self.design)
        self.evaluate_at = evaluate_at
        self._last: dict = {}

    @classmethod
    def default(cls, model, *, sample_time: float, reference, bandwidth: float | None = None) -> RigidHinf:
        """H∞ law (6.3.12) + (6.3.19) designed from the model, γ = :data:`GAMMA_FACTOR` √λmax(R).

        Weights: diagonal R and Q = diag(β1, β2) with K_i = √(β1,i/β2,i) and R⁻¹_i = β2,i (see
        :func:`rigid_weights`: τ2 = -R⁻¹ s for any γ). On a FlexibleJointArm the law feeds the link motion
        back through the springs, and the two rigid poles -K_i, -R⁻¹_i/J_i (J_i = max M_ii + Jm_i) are
        placed apart per joint on the sampled one-joint model by :func:`rigid_link_gains` (inside the Routh
        bound of link-only feedback through the damped spring, k_v = J K + R⁻¹ < J Dm/Jm, and the
        smallest one-period radius), not tied as in the print (K = ω, R⁻¹ = J ω), which leaves a light wrist
        a pole below the check's margin. On a RigidArm: :func:`rigid_weights` with
        :func:`flexarm.control.defaults.joint_design`'s ω_i (both poles at -ω_i). ``bandwidth`` (the retune
        knob of :func:`flexarm.analysis.checked_law`) is the fastest joint's R⁻¹_i/J_i; it scales K and R⁻¹
        together, so each joint's slow pole stays the same fraction of it. Structural choice: the nominal
        part at the measured state
        (``evaluate_at="measured"``): evaluated along the reference it leaves the gravity's stiffness ∂G/∂q
        uncompensated, which the bandwidth that link-only feedback through the spring allows cannot hold
        (the panda's joint 2 at 2 ms: no stable setting).

        Parameters
        ----------
        model : FlexibleJointArm or RigidArm
            Enters by its rigid limit M + Jm, D + Dm.
        sample_time : float
            T [s].
        reference : Reference
        bandwidth : float, optional
            The fastest joint's s-loop rate R⁻¹_i/J_i [rad/s]; None: derived.
        """
        from flexarm.control.defaults import attach

        d, design = _rigid_default(model, sample_time, reference, bandwidth, GAMMA_FACTOR)
        return attach(cls(model, design, evaluate_at="measured"), d)

    def _kernel(self):
        """The compiled step (``flexarm.control._native_laws``), or None for the Python path (``native=False``,
        ``FLEXARM_NATIVE=0``, no library, continuous joints); decided at the first call."""
        k = self.__dict__.get("_compiled", _UNDECIDED)
        if k is _UNDECIDED:
            k = self._compiled = _native_laws.arm_kernel(self.arm) if getattr(self, "native", True) else None
        return k

    def __getstate__(self):
        """Pickles leave the compiled kernel behind (the unpickled law finds its own when it runs)."""
        return without_kernel(self.__dict__)

    def torque(self, q1, v1, ref) -> np.ndarray:
        """The law as a function of the state and a ReferenceSample (used by ``__call__`` and by
        continuous-time checks)."""
        if (kernel := self._kernel()) is not None:
            link, n = self.link, self.n
            frame = native_frame(self, kernel, "rigid")
            np.concatenate((q1, v1, ref.q, ref.dq, ref.ddq), out=frame.buf[:5 * n])
            frame.constants(self, 5 * n, (link.K, link.Ge, link.Gv, self.J_add, self.D))
            out = kernel.rigid(frame, self.evaluate_at == "measured").copy()
            if finite_sum(out[:n]):  # else the Python path reports the non-finite input (or returns the same)
                self._last = {"s": out[n:]}
                return out[:n]
        e, de = q1 - ref.q, v1 - ref.dq
        if self.evaluate_at == "reference":
            q, v, vd = ref.q, ref.dq, ref.dq
        else:
            q, v, vd = q1, v1, v1
        M = self.arm.M(q) + self.J_add
        C = self.arm.C(q, v)
        K = self.link.K
        # the products summed in order (dot_rows), as the compiled step
        tau1 = dot_rows(M, ref.ddq - dot_rows(K, de)) + dot_rows(C, ref.dq - dot_rows(K, e)) + self.arm.G(q) \
            + self.D * vd
        tau2 = self.link.tau2(e, de)
        self._last = {"s": de + dot_rows(K, e)}
        return tau1 + tau2

    def __call__(self, t, y, ref):
        return self.torque(y.q1, y.v1, ref)

    def internals(self):
        return self._last

    def compiled(self) -> CompiledLaw | None:
        """The simulator's ``rigid_hinf`` kernel (the whole rollout in C, s logged there, bitwise this law's
        ``__call__``): K, T22⁻¹R⁻¹T21, T22⁻¹R⁻¹T22, J_add and D = D + Dm on the model's rigid-body dynamics, which
        the simulator takes only when it is the plant's own (``model=self``: this law's ``arm``). None with
        ``native=False``, for continuous joints and for a subclass that changes the law (RigidH2 only picks
        the structure and the design)."""
        if type(self) not in (RigidHinf, RigidH2) or not getattr(self, "native", True) \
                or self.arm.model.nq != self.n:
            return None
        link = self.link
        return CompiledLaw("rigid_hinf", (self.D,), model=self, matrices=(link.K, link.Ge, link.Gv, self.J_add),
                           logs=("s",), options=(int(self.evaluate_at == "measured"),))


class RigidH2(RigidHinf):
    """H2 law (6.2.12) + (6.2.19): exact computed-torque part at the measured state, U = -R⁻¹T2 e_l.

    ``design`` should come from :func:`~flexarm.control.hinf_design.h2_design` (γ = ∞); an H∞ design is
    accepted too (then this is (6.3.19) with the (6.2.12) compensation). ``native=False`` forces the Python
    path (see :class:`RigidHinf`).
    """

    def __init__(self, model, design: HinfDesign, *, native: bool = True):
        super().__init__(model, design, evaluate_at="measured", native=native)

    @classmethod
    def default(cls, model, *, sample_time: float, reference, bandwidth: float | None = None) -> RigidH2:
        """H2 law (6.2.12) + (6.2.19) designed from the model: the H2 design (γ = ∞) of the weights of
        :func:`rigid_weights` (see :meth:`RigidHinf.default`)."""
        from flexarm.control.defaults import attach

        d, design = _rigid_default(model, sample_time, reference, bandwidth, None)
        return attach(cls(model, design), d)


def drive_bounds(bounds, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drive-parameter uncertainty bounds of (6.4.x) for :class:`FlexibleHinf`'s robust terms (not the
    observer's ρ0..ρ3 of (5.5.6), :func:`flexarm.observers.robust_bounds`).

    (ρ̄_J [kg m²], ρ̄_D [N m s/rad], ρ̄_K [N m/rad]), each (n,), from a
    :class:`~flexarm.flexjoint.uncertainty.Bounds` (6.5: ρ̄2 = (ΔJm1, ΔDm1, ΔJm2, ΔDm2), ρ̄k = (ΔKs1, ΔKs2))
    or a mapping with those keys."""
    delta = getattr(bounds, "delta", bounds)
    out = []
    for key in ("rotor_inertia", "motor_damping", "stiffness"):
        val = np.broadcast_to(np.asarray(delta.get(key, 0.0), dtype=float), (n,)).copy()
        if not np.all(np.isfinite(val)) or np.any(val < 0):
            raise ConfigError(f"bounds: delta of {key} must be finite and >= 0, got {val}")
        out.append(val)
    return out[0], out[1], out[2]


class FlexibleHinf(Law):
    """Robust H∞ law for arms with flexible joints, (6.4.3) + (6.4.6) or (6.4.13) (see module docstring).

    Parameters
    ----------
    model : FlexibleJointArm
        Nominal model (M0, C0, D0, G0, Jm0, Dm0, Ks0), e.g. ``thesis.scara2_nominal()``.
    design : HinfDesign
        Link-subsystem design (T21, T22, R).
    kp : float or (n,)
        Motor gain K_p [N m s/rad] on s_m (the thesis gives none; see :func:`kp_rule`).
    feedback : "link" or "motor"
        "link": (6.4.6), W e_l with link measurements; "motor": (6.4.13), W e_m, motor encoders only.
    bounds : Bounds or mapping, optional
        Uncertainty half-widths of rotor_inertia, motor_damping, stiffness (per joint) for t_m, t_k;
        None: no robust terms.
    robust : "boundary", "sign" or "none"
        Form of the robust terms (boundary layer, literal discontinuous switch, none).
    boundary : float or (n,)
        Boundary-layer width φ on s_m [rad/s] for ``robust="boundary"``.
    gravity : "reference" or "estimate"
        Where G0 enters: "reference", as printed, only in τ_ff of (6.4.3) at q1d; "estimate" adds
        G0(q̂1) - G0(q1d) to u, q̂1 = q1d + ε1 the law's own link estimate (q1 for (6.4.6), q1d + e_m for
        (6.4.13): the motor error stands for the link error, as in W ε). Linearised, the added term is
        ∂G0/∂q (q̂1 - q1d): it cancels the gravity's stiffness that the feedforward leaves to the feedback
        (the motor-side gravity compensation of elastic-joint PD control; at rest q1 → q1d to first order
        in ∂G/∂q / Ks). :meth:`default` uses "estimate".
    native : bool
        Run the law's step compiled (``flexarm.control._native_laws``, bitwise the same results) when the
        kernel is available; False forces the Python path (the reference), as does ``FLEXARM_NATIVE=0``.
    """

    #: What the default construction (``feedback="motor"``, (6.4.13)) measures; an instance sets its own.
    measures = frozenset({"q2", "v2"})

    def __init__(self, model: FlexibleJointArm, design: HinfDesign, *, kp, feedback: str = "link", bounds=None,
                 robust: str = "boundary", boundary=0.05, gravity: str = "reference", native: bool = True):
        if not isinstance(model, FlexibleJointArm):
            raise ConfigError(f"model must be a FlexibleJointArm, got {type(model).__name__}")
        if feedback not in ("link", "motor"):
            raise ConfigError(f"feedback must be 'link' or 'motor', got {feedback!r}")
        if gravity not in GRAVITY_FORMS:
            raise ConfigError(f"gravity must be one of {GRAVITY_FORMS}, got {gravity!r}")
        self.gravity = gravity
        if robust not in ROBUST_FORMS:
            raise ConfigError(f"robust must be one of {ROBUST_FORMS}, got {robust!r}")
        self.model, self.n = model, model.n
        self.design = _check_design(design, model.n)
        self.link = _LinkHinf(self.design)
        self.kp = gain(kp, model, "kp")
        self.feedback = feedback
        self.measures = frozenset({"q1", "v1", "q2", "v2"} if feedback == "link" else {"q2", "v2"})
        self.robust = robust if bounds is not None else "none"
        if bounds is not None:
            self.rho_J, self.rho_D, self.rho_K = drive_bounds(bounds, model.n)
        else:
            z = np.zeros(model.n)
            self.rho_J, self.rho_D, self.rho_K = z, z, z
        self.phi = gain(boundary, model, "boundary")
        self.native = bool(native)
        self._last: dict = {}

    @classmethod
    def default(cls, model, *, sample_time: float, reference, bandwidth: float | None = None,
                feedback: str = "motor") -> FlexibleHinf:
        """(6.4.3) + (6.4.13) designed from the model (no robust terms: the model states no uncertainty).

        Why not :func:`kp_rule`: with motor feedback only, (6.4.13) acts on the motor error e_m as
        u = -(Jm + M0) K ė_m - P (ė_m + K e_m) + ..., P = R⁻¹ + K_p, i.e. a motor PD of velocity gain
        K_v = (Jm + M_ii) K_i + P_i and position gain P_i K_i whose error poles are -K_i and -P_i/(Jm + M_ii):
        always (over)damped, so its stiffness is bounded by its velocity gain, P K ≤ K_v² / (4 (Jm + M_ii)).
        Sampled, K_v acts at high frequency on the rotor alone (b = K_v T / Jm < 2 with a zero-order hold),
        while the stiffness must exceed the gravity's |∂G_ii/∂q_i| that (6.4.3) leaves uncompensated (G0 at
        q1d only). A heavy link on a light rotor (the panda's joint 2: M = 3.1, Jm = 0.057 kg m² at 2 ms)
        leaves a narrow window, which a continuous margin (kp_rule) or a motor-loop rate without M_ii misses,
        and none at all when K_v = 2 Jm/T cannot give the stiffness: the Kinova Gen3's joint 2 (M = 2.7,
        Jm = 0.019 kg m², κ = 36 N m/rad at 2 ms: (2 Jm/T)²/(4 J) = 34 N m/rad). The default therefore
        evaluates G0 also at the law's link estimate (``gravity="estimate"``: u += G0(q1d + e_m) - G0(q1d),
        whose linearisation ∂G0/∂q e_m cancels the stiffness (6.4.3) leaves to the feedback; departure from
        the print, which has G0(q1d) only), and :func:`motor_only_gains` picks (K_i, P_i) per joint on the
        sampled model of the joint itself (link M_ii, rotor Jm_i, spring Ks_i, damping Dm_i, gravity
        stiffness ±κ_i along the reference, compensated, T): the pair with the smallest spectral radius of its
        one-period map.

        * link design: :func:`rigid_weights` on the *link* inertia with ω_i = K_i (R⁻¹_i = M_ii K_i, as W uses
          M0 of the links), γ = :data:`GAMMA_FACTOR` √λmax(R); K_p,i = P_i - R⁻¹_i (> 0);
        * K_i never above :func:`flexarm.control.defaults.joint_design`'s ω_i (sampling and joint-mode
          limits of the link loop);
        * ``bandwidth`` (the retune knob of :func:`flexarm.analysis.checked_law`) scales K and P together
          (the fastest K_i gets ``bandwidth``): lowering it lowers b on every joint, which the coupling of the
          joints through M0 K (off-diagonal velocity feedback between rotors) may need.

        Parameters
        ----------
        model : FlexibleJointArm
        sample_time : float
            T [s].
        reference : Reference
            Needs four derivatives (q2d of (6.4.3) differentiates q1d twice more).
        bandwidth : float, optional
            The fastest joint's K_i [rad/s]; None: derived.
        feedback : "motor" or "link"
            (6.4.13), the default: the motor-only law is collocated; or (6.4.6), whose link feedback W e_l acts
            on the motor through the spring: then K_p comes from :func:`kp_rule` over (0.25, 0.5, 0.75, 1) ×
            Jm ω_m (ω_m of :func:`flexarm.control.defaults.motor_loop_rate`) as before (on a UR5 with 8 Hz
            joints no c ≤ 1 keeps the continuous loop stable at any bandwidth tried).
        """
        from dataclasses import replace

        from flexarm.control.defaults import attach, joint_design, motor_loop_rate
        from flexarm.control.hinf_design import hinf_design

        if not isinstance(model, FlexibleJointArm):
            raise ConfigError(f"model must be a FlexibleJointArm, got {type(model).__name__}")
        if feedback == "motor":
            d = joint_design(model, sample_time=sample_time, reference=reference, flexible_aware=True)
            K, P = motor_only_gains(model, d, reference, gravity="estimate")
            if bandwidth is not None:
                if not (isinstance(bandwidth, (int, float, np.floating)) and np.isfinite(bandwidth) and bandwidth > 0):
                    raise ConfigError(f"bandwidth must be a finite number > 0 [rad/s], got {bandwidth!r}")
                r = float(bandwidth) / float(K.max())
                K, P = r * K, r * P
            link = replace(d, inertia=d.link_inertia, omega=K)
            R, Q = rigid_weights(link)
            design = hinf_design(GAMMA_FACTOR * math.sqrt(R.max()), np.diag(R), np.diag(Q))
            kp = P - d.link_inertia * K
            return attach(cls(model, design, kp=kp, feedback=feedback, gravity="estimate"), replace(d, omega=K))
        d = joint_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth,
                         flexible_aware=True)
        link = replace(d, inertia=d.link_inertia)
        R, Q = rigid_weights(link)
        design = hinf_design(GAMMA_FACTOR * math.sqrt(R.max()), np.diag(R), np.diag(Q))
        scale = model.rotor_inertia * motor_loop_rate(d, d.omega)
        kp, _ = kp_rule(model, design, reference, feedback=feedback, points=5, grid=DEFAULT_KP_GRID, scale=scale)
        return attach(cls(model, design, kp=kp, feedback=feedback), d)

    # ------------------------------------------------------------------ (6.4.3)
    def motor_reference(self, ref):
        """q2d, q̇2d, q̈2d of (6.4.3) and τ_ff = Ks0 (q2d - q1d), along the reference only."""
        arm, D0 = self.model.arm, self.model.link_damping

        def tau_ff(s, q, v):
            a = ref.ddq + s * ref.d3q + 0.5 * s * s * ref.d4q
            return arm.inverse_dynamics(q, v, a, damping=D0)

        tau, dtau, ddtau = derivatives_along(tau_ff, ref.q, ref.dq, ref.ddq, ref.d3q)
        return desired_motor_trajectory(ref, tau, dtau, ddtau, self.model.stiffness), tau

    def robust_terms(self, s_m, ddq_rm, dq_rm, dq_kd) -> np.ndarray:
        """t_m + t_k (per joint), 6.5's component-wise form, literal or with boundary layer."""
        if self.robust == "none":
            return np.zeros(self.n)
        amp = self.rho_J * np.abs(ddq_rm) + self.rho_D * np.abs(dq_rm) + self.rho_K * np.abs(dq_kd)
        sw = np.sign(s_m) if self.robust == "sign" else np.clip(s_m / self.phi, -1.0, 1.0)
        return amp * sw

    def _kernel(self):
        """The compiled step (``flexarm.control._native_laws``), or None for the Python path (``native=False``,
        ``FLEXARM_NATIVE=0``, no library, continuous joints); decided at the first call."""
        k = self.__dict__.get("_compiled", _UNDECIDED)
        if k is _UNDECIDED:
            k = self._compiled = _native_laws.kernel(self.model, self.model) if self.native else None
        return k

    def __getstate__(self):
        """Pickles leave the compiled kernel behind (the unpickled law finds its own when it runs)."""
        return without_kernel(self.__dict__)

    def torque(self, q1, v1, q2, v2, ref) -> np.ndarray:
        """The law from the state (q1, v1 ignored by the motor-only law) and a ReferenceSample."""
        m = self.model
        if (kernel := self._kernel()) is not None:
            link, n = self.link, self.n
            if q1 is None:
                q1 = v1 = ref.q  # not read by the motor-only law
            frame = native_frame(self, kernel, "hinf")
            np.concatenate((q1, v1, q2, v2, ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q), out=frame.buf[:9 * n])
            frame.constants(self, 9 * n, (link.K, link.Ge, link.Gv, m.rotor_inertia, m.motor_damping, m.stiffness,
                                          m.link_damping, self.kp, self.rho_J, self.rho_D, self.rho_K, self.phi))
            out = kernel.hinf(frame, _FEEDBACK.index(self.feedback), _ROBUST_CODES.index(self.robust),
                              GRAVITY_FORMS.index(self.gravity)).copy()
            if finite_sum(out[:n]):  # else the Python path reports the non-finite input (or returns the same)
                self._last = {"q2d": out[n:2 * n], "s_m": out[2 * n:3 * n], "t_robust": out[3 * n:]}
                return out[:n]
        mt, tau = self.motor_reference(ref)
        K = self.link.K
        em1, em2 = q2 - mt.q, v2 - mt.dq
        s_m = em2 + dot_rows(K, em1)
        dq_rm = mt.dq - dot_rows(K, em1)
        ddq_rm = mt.ddq - dot_rows(K, em2)
        if self.feedback == "link":
            e, de = q1 - ref.q, v1 - ref.dq
        else:
            e, de = em1, em2
        M0, C0 = m.arm.M(ref.q), m.arm.C(ref.q, ref.dq)
        We = self.link.W(M0, C0, e, de)
        t = self.robust_terms(s_m, ddq_rm, dq_rm, mt.q - ref.q)
        u = m.rotor_inertia * ddq_rm + m.motor_damping * dq_rm + tau - self.kp * s_m - We - t
        if self.gravity == "estimate":
            u = u + m.arm.G(ref.q + e) - m.arm.G(ref.q)
        self._last = {"q2d": mt.q, "s_m": s_m, "t_robust": t}
        return u

    def __call__(self, t, y, ref):
        if self.feedback == "link":
            return self.torque(y.q1, y.v1, y.q2, y.v2, ref)
        return self.torque(None, None, y.q2, y.v2, ref)

    def internals(self):
        return self._last

    def compiled(self) -> CompiledLaw | None:
        """The simulator's ``flexible_hinf`` kernel (the whole rollout in C, q2d, s_m and t_robust logged there,
        bitwise this law's ``__call__``) on the model's rigid-body dynamics, which the simulator takes only when
        the model is the plant itself. None with ``native=False``, for continuous joints and for a subclass."""
        m = self.model
        if type(self) is not FlexibleHinf or not getattr(self, "native", True) or m.arm.model.nq != self.n:
            return None
        link = self.link
        return CompiledLaw("flexible_hinf", (m.rotor_inertia, m.motor_damping, m.stiffness, m.link_damping, self.kp,
                                             self.rho_J, self.rho_D, self.rho_K, self.phi), model=m,
                           matrices=(link.K, link.Ge, link.Gv), logs=("q2d", "s_m", "t_robust"),
                           options=(_FEEDBACK.index(self.feedback), _ROBUST_CODES.index(self.robust),
                                    GRAVITY_FORMS.index(self.gravity)))


#: Velocity-gain ratios b = K_v T / Jm searched by :func:`motor_only_gains` (Jury's limit is b < 2).
MOTOR_B_GRID = tuple(np.round(np.linspace(0.1, 1.9, 19), 2))
#: Number of K_i values searched per joint (geometric, from :data:`MOTOR_K_SPAN` × the cap up to the cap).
MOTOR_K_POINTS = 24
MOTOR_K_SPAN = 1e-2


def joint_loop_map(M, Jm, Ks, Dm, kappa, T, *, link_damping=0.0) -> tuple[np.ndarray, np.ndarray]:
    """(Φ (4, 4), Γ (4,)) of one joint's free motion over one period with a zero-order hold on its motor.

    The joint alone, state (q1, q̇1, q2, q̇2): link M on a spring Ks to a rotor Jm (damping Dm), the
    gravity's linearised stiffness κ destabilising the link (M q̈1 = Ks (q2 - q1) + κ q1 - D q̇1, D the
    link damping)."""
    from scipy.linalg import expm

    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [(kappa - Ks) / M, -link_damping / M, Ks / M, 0.0],
                  [0.0, 0.0, 0.0, 1.0],
                  [Ks / Jm, 0.0, -Ks / Jm, -Dm / Jm]])
    Bm = np.array([0.0, 0.0, 0.0, 1.0 / Jm])
    E = expm(np.block([[A, Bm[:, None]], [np.zeros((1, 5))]]) * T)
    return E[:4, :4], E[:4, 4]


def joint_loop_radius(M, Jm, Ks, Dm, kappa, K, P, T, *, gravity_compensated=False):
    """Spectral radius of one joint's one-period map (:func:`joint_loop_map`) under (6.4.13):
    u = -((Jm + M) K + P) q̇2 - (P + Dm) K q2 held over T (the law's feedback on e_m, its Dm q̇_rm term
    included); with ``gravity_compensated`` (``gravity="estimate"`` of :class:`FlexibleHinf`) also
    -κ q2, the linearised G0(q1d + e_m) - G0(q1d).

    Parameters
    ----------
    M, Jm : float
        Link inertia M_ii and rotor inertia Jm_i [kg m²].
    Ks : float
        Joint stiffness [N m/rad].
    Dm : float
        Motor damping [N m s/rad].
    kappa : float
        Gravity stiffness κ [N m/rad] (> 0 destabilising).
    K : float or array
        Sliding-surface slope [rad/s].
    P : float or array, same shape as K
        R⁻¹ + K_p [N m s/rad].
    T : float
        Sample time [s].
    gravity_compensated : bool
        The law compensates κ at its link estimate (``gravity="estimate"``).

    Returns
    -------
    float or array
        The spectral radius (one per (K, P) pair)."""
    Phi, Gam = joint_loop_map(M, Jm, Ks, Dm, kappa, T)
    K, P = np.broadcast_arrays(np.asarray(K, dtype=float), np.asarray(P, dtype=float))
    F = np.zeros((*K.shape, 4))
    F[..., 2] = (P + Dm) * K + (kappa if gravity_compensated else 0.0)
    F[..., 3] = (Jm + M) * K + P
    closed = Phi - Gam[:, None] * F[..., None, :]
    rho = np.abs(np.linalg.eigvals(closed)).max(axis=-1)
    return float(rho) if rho.ndim == 0 else rho


def motor_only_gains(model: FlexibleJointArm, design, reference, *, gravity: str = "reference"
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) (n,) of :meth:`FlexibleHinf.default`'s motor-only law, joint by joint (see its docstring).

    Joint i is taken alone (:func:`joint_loop_radius`) with its largest link inertia M_ii and gravity
    stiffness κ_i = max |∂G_ii/∂q_i| along the reference, its rotor Jm_i, spring Ks_i and motor damping
    Dm_i, at the sample time T: over K_i (:data:`MOTOR_K_POINTS` geometric values up to the link loop's
    ω_i of ``design``) and b = ((Jm + M) K + P) T / Jm (:data:`MOTOR_B_GRID`, inside Jury's b < 2) with
    K_p = P - M_ii K_i > 0, the pair of smallest radius wins. The physics the choice weighs: a larger K or
    b stiffens the joint against gravity (P K ≤ K_v²/(4 (Jm + M))) and speeds the error decay, until the
    sampled rotor loop (rotor on its spring, velocity gain K_v held over T) oscillates at the sample rate.
    With ``gravity="estimate"`` the law cancels κ_i (:class:`FlexibleHinf`'s ``gravity``): the radius is the
    worse of ±κ_i, compensated, and the stiffness no longer has to exceed κ_i.

    Parameters
    ----------
    model : FlexibleJointArm
        The model the law is designed from.
    design : JointDesign
        :func:`flexarm.control.defaults.joint_design` (``flexible_aware=True``): M_ii, the cap ω_i, T.
    reference : Reference
        κ_i is taken along it.
    gravity : "reference" or "estimate"
        :class:`FlexibleHinf`'s ``gravity`` the gains are for.

    Returns
    -------
    (K [rad/s], P [N m s/rad]) : ((n,), (n,))"""
    from flexarm.control.defaults import reference_configurations

    arm = model.arm
    qs = reference_configurations(reference)
    kappa = np.max([np.abs(np.diag(arm.gravity_derivative(q))) for q in qs], axis=0)
    M, Jm = design.link_inertia, np.asarray(model.rotor_inertia, dtype=float)
    Ks, Dm = np.asarray(model.stiffness, dtype=float), np.asarray(model.motor_damping, dtype=float)
    T = design.sample_time
    K = np.empty(model.n)
    P = np.empty(model.n)
    b = np.asarray(MOTOR_B_GRID, dtype=float)
    for i in range(model.n):
        Mi = max(float(M[i]), 1e-9 * float(Jm[i]))
        k = np.geomspace(MOTOR_K_SPAN * design.omega[i], design.omega[i], MOTOR_K_POINTS)[:, None]
        p = b[None, :] * Jm[i] / T - (Jm[i] + Mi) * k
        feasible = p - Mi * k > 0
        if not feasible.any():
            raise ConfigError(f"motor_only_gains: no (K, P) with K_p > 0 for joint {arm.joint_names[i]!r}")
        kk, pp = np.broadcast_arrays(k, p)
        if gravity == "estimate":  # compensated: the sign of ∂G_ii/∂q_i matters no more, both are weighed
            rho = np.maximum(*(joint_loop_radius(Mi, Jm[i], Ks[i], Dm[i], k, kk[feasible], pp[feasible], T,
                                                 gravity_compensated=True) for k in (kappa[i], -kappa[i])))
        else:
            rho = joint_loop_radius(Mi, Jm[i], Ks[i], Dm[i], kappa[i], kk[feasible], pp[feasible], T)
        j = int(np.argmin(rho))
        K[i], P[i] = kk[feasible][j], pp[feasible][j]
    return K, P


# ----------------------------------------------------------------------------- linearised loop, K_p rule
def continuous_loop_matrix(plant: FlexibleJointArm, law, ref_sample, x=None, eps: float = 1e-6) -> np.ndarray:
    """A = ∂/∂x [f(x, law(x))] of the continuous closed loop (no sampling) at x (default: on the
    reference, motor at the nominal q2d), by central differences; (4n, 4n)."""
    n = plant.n
    if x is None:
        q2d = law.motor_reference(ref_sample)[0] if hasattr(law, "motor_reference") else None
        x = plant.state(ref_sample.q, ref_sample.dq, None if q2d is None else q2d.q,
                        ref_sample.dq if q2d is None else q2d.dq)

    def f(z):
        y = Measurement(ref_sample.t, {"q1": z[:n], "v1": z[n:2 * n], "q2": z[2 * n:3 * n], "v2": z[3 * n:]})
        return plant.dynamics(z, law(ref_sample.t, y, ref_sample), ref_sample.t)

    A = np.empty((4 * n, 4 * n))
    for i in range(4 * n):
        h = eps * max(1.0, abs(x[i]))
        zp, zm = x.copy(), x.copy()
        zp[i] += h
        zm[i] -= h
        A[:, i] = (f(zp) - f(zm)) / (2 * h)
    return A


def continuous_abscissa(plant, law, ref_sample) -> float:
    """max Re λ of :func:`continuous_loop_matrix` (< 0: the continuous linearised loop is stable)."""
    return float(np.linalg.eigvals(continuous_loop_matrix(plant, law, ref_sample)).real.max())


#: Grid of K_p / R⁻¹ ratios searched by :func:`kp_rule`.
KP_GRID = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
KP_RULE = ("K_p = c·R⁻¹ (scalar, both joints) with c from KP_GRID maximising the stability margin -max Re λ of "
           "the continuous closed loop linearised on the nominal model at 9 points of the reference; "
           "within 2 % of the best margin the smallest c wins (cheaper to sample)")


#: Grid of K_p / (Jm ω_m) ratios of :meth:`FlexibleHinf.default` (all within the motor loop's sampled limit).
DEFAULT_KP_GRID = (0.25, 0.5, 0.75, 1.0)


def kp_rule(model: FlexibleJointArm, design: HinfDesign, reference, *, feedback: str = "link", bounds=None,
            points: int = 9, grid=KP_GRID, scale=None, on_unstable: str = "raise"):
    """The documented K_p choice (:data:`KP_RULE`): returns (K_p, margin [1/s]).

    The thesis gives no K_p. With link information the non-collocated feedback W e_l acts on the motor
    and destabilises the joint mode unless K_p damps it: the continuous loop needs K_p above about
    1.4-1.9 R⁻¹ on the SCARA; too large a K_p ties the motor rigidly and leaves the link mode lightly
    damped again. The margin is computed on the *nominal* model (the controller never sees the truth).

    Parameters
    ----------
    model : FlexibleJointArm
        The nominal model.
    design : HinfDesign
        The link design (R, T21, T22).
    reference : Reference
        The margin is the worst over ``points`` instants of it.
    feedback : "link" or "motor"
    bounds : optional
        Robust-term bounds passed to :class:`FlexibleHinf`.
    points : int
        Instants of the reference.
    grid : sequence of float
        The ratios c searched.
    scale : float or (n,), optional
        K_p = c · scale [N m s/rad]; default the mean of diag(R⁻¹) (a scalar K_p, the thesis cases).
    on_unstable : "raise" or "warn"
        What to do when even the best c leaves the continuous loop unstable (margin <= 0): raise
        ConfigError (default) or warn and return it.

    Returns
    -------
    (K_p, margin) : (float or (n,), float)
        K_p a float when ``scale`` is None, else (n,); margin = -max Re λ [1/s] (> 0: stable).
    """
    if on_unstable not in ("raise", "warn"):
        raise ConfigError(f"on_unstable must be 'raise' or 'warn', got {on_unstable!r}")
    base = float(np.mean(np.diag(design.Rinv))) if scale is None else gain(scale, model, "scale")
    ts = np.linspace(0.0, reference.duration, points)
    samples = [reference(float(t)) for t in ts]
    best = []
    for c in grid:
        law = FlexibleHinf(model, design, kp=c * base, feedback=feedback, bounds=bounds)
        margin = -max(continuous_abscissa(model, law, r) for r in samples)
        best.append((margin, c))
    top = max(m for m, _ in best)
    c = min(c for m, c in best if m >= top - 0.02 * abs(top))
    margin = next(m for m, cc in best if cc == c)
    if margin <= 0:
        msg = (f"kp_rule: no K_p = c·{'R⁻¹' if scale is None else 'scale'} with c in {tuple(grid)} makes the "
               f"continuous closed loop ({feedback} feedback) stable on the model: best margin {margin:.4g} 1/s "
               f"(max Re λ = {-margin:.4g} > 0) at c = {c:g}; lower the link bandwidth (R⁻¹, K) or change the grid")
        if on_unstable == "raise":
            raise ConfigError(msg)
        warnings.warn(msg, stacklevel=2)
    return c * base, margin


__all__ = ["DEFAULT_KP_GRID", "GAMMA_FACTOR", "KP_RULE", "MOTOR_B_GRID", "MOTOR_K_POINTS", "MOTOR_K_SPAN",
           "RIGID_RATE_POINTS", "RIGID_RATE_RANGE", "RIGID_RATIO_GRID", "FlexibleHinf", "RigidH2", "RigidHinf",
           "continuous_abscissa", "continuous_loop_matrix", "drive_bounds", "joint_loop_map", "joint_loop_radius",
           "kp_rule", "motor_only_gains", "rigid_link_gains", "rigid_link_radius", "rigid_weights"]
