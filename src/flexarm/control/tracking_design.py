"""Default gains of the chapter 5 tracking laws from the model, the sample time and the reference.

The printed 5.7 gains (K1 = I, K2 = 50 I, K3 = 5 Ks, K4 = Ks) belong to the SCARA of Table 2.2 and are
unstable once sampled (THESIS_NOTES, ch. 5); the working SCARA configuration (``scenarios.ch5.WORKING``)
keeps K4 a small fraction of Ks (T(Dm + K4)/Jm ≈ 1) and feeds the motor inertia Jm Ks⁻¹θ̈d forward instead
of cancelling it with the measured acceleration (κ = 0). :func:`tracking_design` makes the same structural
choices for any arm and derives every number per joint i from the model, T and the reference:

1. **Inertias along the reference** (:func:`flexarm.observers.defaults.reference_inertias`): m_i = max_t
   M_ii(q1d(t)), m_i^eff = min_t 1/(M⁻¹)_ii (the inertia the joint shows with the other links free), J_i =
   m_i + Jm_i.
2. **Bandwidth** ω_b [rad/s], the one knob (:func:`flexarm.analysis.checked_law` lowers it to retune):
   default 0.5/T (ω_b T = 1/2).
3. **Motor loop** (5.4.15): Jm ë_kθ + (Dm + K4) ė_kθ + (Ks + K3) e_kθ = Ks e_q. K4 = 2 ζ_m ω_b Jm - Dm
   (ζ_m = 1/2), capped so the motor velocity rate stays inside the sampling budget, T (Dm + K4)/Jm ≤
   :data:`VELOCITY_BUDGET` (the full-state law's motor velocity gain is Jm K1 + Dm + K4 and is capped the
   same way); K3 = Jm ω_b² - Ks when the drive is softer than the bandwidth, at least J (ω_b/5)², the
   position stiffness the joint needs in the rigid limit (where K3 + K2 K1 acts on the link error), and
   at most VELOCITY_BUDGET Jm / (2 T²) (the discrete motor loop's K3 T²/Jm ≤ half its T (Dm + K4)/Jm, inside
   Jury's K3 T²/(2 Jm) < T (Dm + K4)/Jm).
4. **Link loop** (5.3.4): M ṡ_q + (C + D + K2) s_q + Ks e_q = Ks e_kθ, the link on its spring, damped by K2:
   K2 + D + m_i K1 = 2 ζ_l sqrt(Ks m_i) (ζ_l = 0.3), capped at ω_b m_i and at the sampling budget
   T (K2 + D + m_i K1)/m_i^eff ≤ VELOCITY_BUDGET (the analytic θ̈d feeds Jm (K2 + M K1) M⁻¹ of the link
   velocities to the motor, and (M⁻¹)_ii = 1/m_i^eff); K1 = ω_l / 10, ω_l = min(sqrt(Ks/m_i), ω_b), at most
   half of that budget.
5. **Sampled check of the coupled linear loop** (:func:`loop_radius`): the arm linearised at rest at
   :data:`CHECK_CONFIGURATIONS` instants of the reference (M(q1d) with its couplings, rotors, springs,
   dampings; the law with its analytic θ̇d, θ̈d from the model jet, κ = 0) under a zero-order hold at T must
   have spectral radius below 1 - :data:`SLOW_FRACTION` min(K1) T (the designed slow mode is e^(-K1 T)),
   also with K1, K2 raised by :data:`GAIN_MARGIN`; while it does not, K1 and K2 of the joints that carry
   the dominant eigenvector are lowered by :data:`REDUCTION` (after MAX_REDUCTIONS/2 steps K3, K4 too),
   K1 never below :data:`K1_MIN_RATE`/t_f (t_f the reference's duration; or its step-4 value if lower).
   The floor: e_q = (p + K1)⁻¹ s_q, so K1 is the rate of the loop's slowest designed mode and a K1 lowered
   towards 0 leaves a mode that the loop barely corrects within the move (the iiwa's joint 5, whose link
   mode sqrt(Ks/m_eff) ≈ 2300 rad/s lies above the Nyquist rate at 2 ms, had its K1 lowered 20 times to
   0.02 1/s: radius 1 - 4e-5, short of the check before the run, which asks each mode to decay by e within
   10 t_f, i.e. K1 ≥ 0.1/t_f). The sampling problem of such a joint sits in K2 (the link damping fed
   through θd and its analytic derivatives), which keeps being lowered; K1 = 0.2/t_f is twice that rate.
6. The observer (:func:`flexarm.observers.defaults.observer_gains`) with the same ω_b.

The whole loop (several joints, the observer, gravity) is then what :func:`flexarm.analysis.sampled_stability`
checks; ``law.default_design`` keeps the :class:`TrackingDesign` a default law was built from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexarm.errors import ConfigError
from flexarm.observers.defaults import check_bandwidth, check_sample_time, observer_gains, reference_inertias

#: Motor damping ratio of the designed motor loop.
ZETA_MOTOR = 0.5
#: Damping ratio the link mode gets from K2.
ZETA_LINK = 0.3
#: T × (each designed velocity rate) stays below this.
VELOCITY_BUDGET = 0.25
#: K1 as a fraction of the link loop's rate.
K1_FRACTION = 0.1
#: The rigid-limit position rate as a fraction of the bandwidth.
RIGID_FRACTION = 0.2
#: The per-joint loop must stay stable with K1, K2 raised by this factor.
GAIN_MARGIN = 1.5
#: The per-joint radius must stay below 1 - SLOW_FRACTION K1 T (the slowest designed mode, e^(-K1 T), with margin).
SLOW_FRACTION = 0.25
#: Reference instants at which the coupled loop is checked.
CHECK_CONFIGURATIONS = 5
#: Factor applied to the gains of the joints carrying an unstable mode, and how often at most.
REDUCTION = 0.7
MAX_REDUCTIONS = 40
#: Lowest gain, relative to its natural unit (Jm/T for K4, m/T for K2, 1/T for K1, Ks for K3).
FLOOR = 1e-4
#: Step 5 never lowers K1 below this many 1/t_f (t_f the reference's duration), nor below its step-4 value.
K1_MIN_RATE = 0.2


def _law_matrix(law: str, M, Jm, Ks, D, Dm, K1, K2, K3, K4) -> np.ndarray:
    """u = F (q1, v1, q2, v2) (n, 4n) of the law linearised at rest on q1d = 0 at the inertia M (true link
    state; κ = 0 for the observer law; gravity and velocity terms left out)."""
    n = Ks.size
    q1, v1, q2, v2 = np.split(np.eye(4 * n), 4, axis=0)
    Mi = np.linalg.inv(M)
    a1 = Mi @ (Ks[:, None] * (q2 - q1) - D[:, None] * v1)  # the model jet's q̈1 and q⃛1
    j1 = Mi @ (Ks[:, None] * (v2 - v1) - D[:, None] * a1)
    MK1, c = M * K1[None, :], (lambda x: x[:, None])
    th = -MK1 @ v1 - c(D * K1) * q1 - c(K2) * (v1 + c(K1) * q1)  # (5.3.1): M q̈r + D q̇r - K2 s, q̇r = -K1 q1
    dth = -MK1 @ a1 - c(D * K1) * v1 - c(K2) * (a1 + c(K1) * v1)
    ddth = -MK1 @ j1 - c(D * K1) * a1 - c(K2) * (j1 + c(K1) * a1)
    if law == "full_state":  # (5.3.5)
        qr = dth - c(K1) * (c(Ks) * q2 - th)
        qrr = ddth - c(K1) * (c(Ks) * v2 - dth)
        return c(Jm / Ks) * qrr + c(Dm / Ks) * qr - c(K4 / Ks) * (c(Ks) * v2 - qr) + th
    return th + c(Dm / Ks) * dth - c(K3) * (q2 - th / c(Ks)) - c(K4) * (v2 - dth / c(Ks)) + c(Jm / Ks) * ddth


def loop_radius(law: str, model, M, gains: dict, T: float) -> tuple[float, np.ndarray]:
    """Spectral radius of the law's loop linearised at the link inertia ``M`` under a zero-order hold at T,
    and each joint's share of the dominant eigenvector (step 5 of the module docstring).

    Parameters
    ----------
    law : "observer" or "full_state"
        (5.4.14) with κ = 0, or (5.3.5).
    model : FlexibleJointArm
        Ks, Jm, D, Dm.
    M : (n, n)
        Link inertia matrix [kg m²] at the configuration.
    gains : dict
        K1..K4, (n,) each.
    T : float
        Sample time [s].

    Returns
    -------
    (float, (n,) ndarray)
    """
    Ks, Jm = np.asarray(model.stiffness, float), np.asarray(model.rotor_inertia, float)
    D, Dm = np.asarray(model.link_damping, float), np.asarray(model.motor_damping, float)
    n = Ks.size
    Z, I, Mi = np.zeros((n, n)), np.eye(n), np.linalg.inv(M)
    A = np.block([[Z, I, Z, Z], [-Mi * Ks[None, :], -Mi * D[None, :], Mi * Ks[None, :], Z], [Z, Z, Z, I],
                  [np.diag(Ks / Jm), Z, -np.diag(Ks / Jm), -np.diag(Dm / Jm)]])
    B = np.vstack([Z, Z, Z, np.diag(1.0 / Jm)])
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((n, 5 * n))]]) * T)
    F = _law_matrix(law, M, Jm, Ks, D, Dm, *(np.asarray(gains[k], float) for k in ("K1", "K2", "K3", "K4")))
    w, V = np.linalg.eig(E[:4 * n, :4 * n] + E[:4 * n, 4 * n:] @ F)
    k = int(np.argmax(np.abs(w)))
    share = np.abs(V[:, k]).reshape(4, n).max(axis=0)
    return float(np.abs(w[k])), share / share.max()


@dataclass(frozen=True)
class TrackingDesign:
    """What :func:`tracking_design` chose (arrays are per joint, (n,)).

    Attributes
    ----------
    law : "observer" or "full_state"
    gains : dict
        K1 [1/s], K2 [N m s/rad], K3 [N m/rad], K4 [N m s/rad].
    observer : dict
        Q, lambda1, gamma1, gamma2 of the sliding observer.
    bandwidth : float
        ω_b used [rad/s]; ``derived`` the default one (0.5/T).
    link_inertia, effective_inertia : (n,)
        m_i and m_i^eff [kg m²].
    radius : float
        Largest radius of step 5's linearised loop (over the checked instants, with and without the margin).
    reductions : (n,)
        How often each joint's K1, K2 were lowered by step 5.
    sample_time : float
        T [s].
    """

    law: str
    gains: dict
    observer: dict
    bandwidth: float
    derived: float
    link_inertia: np.ndarray
    effective_inertia: np.ndarray
    radius: float
    reductions: np.ndarray
    sample_time: float

    def __str__(self) -> str:
        g = self.gains
        rows = [f"chapter 5 {self.law} design, T = {1e3 * self.sample_time:g} ms, bandwidth {self.bandwidth:.4g} "
                f"rad/s, linearised radius {self.radius:.4f}",
                f"{'joint':>5} {'M_ii':>9} {'m_eff':>9} {'K1':>8} {'K2':>9} {'K3':>10} {'K4':>9} {'Q':>9} "
                f"{'lambda1':>8} {'lowered':>7}"]
        for i in range(self.link_inertia.size):
            rows.append(f"{i:>5} {self.link_inertia[i]:>9.4g} {self.effective_inertia[i]:>9.4g} {g['K1'][i]:>8.4g} "
                        f"{g['K2'][i]:>9.4g} {g['K3'][i]:>10.4g} {g['K4'][i]:>9.4g} {self.observer['Q'][i]:>9.4g} "
                        f"{self.observer['lambda1'][i]:>8.4g} {self.reductions[i]:>7d}")
        return "\n".join(rows)


def tracking_design(model, *, sample_time: float, reference, bandwidth: float | None = None,
                    law: str = "observer") -> TrackingDesign:
    """Per-joint gains K1..K4 and observer gains of a chapter 5 law (module docstring, steps 1-6).

    Parameters
    ----------
    model : FlexibleJointArm
        The law's model (Ks, Jm, Dm, D and the link inertias).
    sample_time : float
        T [s].
    reference : Reference
        The reference the law will track (inertias and speeds along it).
    bandwidth : float, optional
        ω_b [rad/s]; None: 0.5/T.
    law : "observer" or "full_state"
        :class:`ObserverTracking`/:class:`AdaptiveObserverTracking` ((5.4.14), κ = 0) or
        :class:`FullStateTracking` ((5.3.5)).

    Returns
    -------
    TrackingDesign
    """
    if law not in ("observer", "full_state"):
        raise ConfigError(f"law must be 'observer' or 'full_state', got {law!r}")
    if not hasattr(model, "stiffness"):
        raise ConfigError(f"the chapter 5 laws need a FlexibleJointArm model, got {type(model).__name__}")
    T = check_sample_time(sample_time)
    wb = check_bandwidth(bandwidth, T)
    ri = reference_inertias(model, reference)
    n = model.n
    Ks, Jm = np.asarray(model.stiffness, float), np.asarray(model.rotor_inertia, float)
    D, Dm = np.asarray(model.link_damping, float), np.asarray(model.motor_damping, float)
    K = {k: np.empty(n) for k in ("K1", "K2", "K3", "K4")}
    for i in range(n):
        m, me, J = ri.link_inertia[i], ri.effective_inertia[i], ri.link_inertia[i] + Jm[i]
        kv_max = VELOCITY_BUDGET * me / T  # the link velocity gain K2 + D + m K1 the sampling allows
        k1 = min(K1_FRACTION * min(np.sqrt(Ks[i] / m), wb), 0.5 * kv_max / m)
        k2 = min(2 * ZETA_LINK * np.sqrt(Ks[i] * m), wb * m, kv_max) - D[i] - m * k1
        k4 = min(2 * ZETA_MOTOR * wb * Jm[i], VELOCITY_BUDGET * Jm[i] / T) - Dm[i]
        if law == "full_state":
            k4 -= Jm[i] * k1
        k3 = min(max(Jm[i] * wb**2 - Ks[i], J * (RIGID_FRACTION * wb) ** 2), 0.5 * VELOCITY_BUDGET * Jm[i] / T**2)
        K["K1"][i], K["K2"][i] = k1, max(k2, FLOOR * m / T)
        K["K3"][i], K["K4"][i] = k3, max(k4, FLOOR * Jm[i] / T)
    # step 5: the coupled loop at CHECK_CONFIGURATIONS instants of the reference, with and without the margin
    picks = np.unique(np.linspace(0, ri.configurations.shape[0] - 1, CHECK_CONFIGURATIONS).round().astype(int))
    Ms = [model.arm.M(ri.configurations[k]) for k in picks]
    steps = np.zeros(n, dtype=int)

    def worst():
        out, share = 0.0, np.zeros(n)
        for M in Ms:
            for g in (1.0, GAIN_MARGIN):
                trial = {**K, "K1": g * K["K1"], "K2": g * K["K2"]}
                r, sh = loop_radius(law, model, M, trial, T)
                if r > out:
                    out, share = r, sh
        return out, share

    radius, share = worst()
    k1_min = np.minimum(K["K1"], K1_MIN_RATE / float(reference.duration))
    while radius > 1.0 - SLOW_FRACTION * float(K["K1"].min()) * T and steps.max() < MAX_REDUCTIONS:
        lower = share >= (0.5 if steps.max() < MAX_REDUCTIONS // 4 else 0.05)  # the joints carrying the mode
        steps[lower] += 1
        for key in ("K1", "K2"):
            K[key] = np.where(lower, REDUCTION * K[key], K[key])
        K["K1"] = np.maximum(K["K1"], k1_min)
        for key in ("K3", "K4"):
            K[key] = np.where(lower & (steps > MAX_REDUCTIONS // 2), REDUCTION * K[key], K[key])
        radius, share = worst()
    if radius > 1.0 - SLOW_FRACTION * float(K["K1"].min()) * T:
        bad = [model.arm.joint_names[i] for i in np.flatnonzero(share >= 0.5)]
        raise ConfigError(f"{law} tracking design: no sampled-stable gains at T = {T} s and bandwidth {wb:.4g} rad/s "
                          f"(linearised radius {radius:.4f}, dominated by joints {bad}); lower the bandwidth or the "
                          "sample time")
    obs = observer_gains(model, sample_time=T, reference=reference, bandwidth=wb, inertias=ri)
    derived = check_bandwidth(None, T)
    return TrackingDesign(law, K, obs, wb, derived, ri.link_inertia, ri.effective_inertia, radius, steps, T)


__all__ = ["GAIN_MARGIN", "K1_MIN_RATE", "VELOCITY_BUDGET", "TrackingDesign", "loop_radius", "tracking_design"]
