"""Theorem 5.4.2's (and 5.5.1's) sufficient conditions for a gain set, and the true Lyapunov function along a
run: what analyses a chapter-5 tracking law (:mod:`flexarm.control.tracking`) rather than controls with it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexarm.control._common import gain
from flexarm.errors import ConfigError
from flexarm.observers.sliding import LinkModel


@dataclass(frozen=True)
class TrackingConditions:
    """Conditions (5.4.16)-(5.4.17) / (5.5.13)-(5.5.14) of Theorems 5.4.2 / 5.5.1 for a gain set.

    Δ1..Δ3 and ``margin_16`` = Δ1Δ2 - Δ3²/4 per joint; ``KD_Q`` = (K2 + D)_e (Q)_e; ``W2_max`` =
    max over the trajectory of ‖W2‖₂ (W2 = M(q̂1)K1 + C(q̂1, q̇r) - K2 on q̂1 = q1d, q̇r = q̇1d; the spectral
    norm is what bounds s_qᵀW2x̃2, W2 being unsymmetric), ``W2_max_eig`` the largest |eigenvalue| seen,
    ``margin_17`` = KD_Q - W2_max²/4; the thesis's printed bound construction is reproduced in
    ``W2_bound_thesis`` and ``KD_Q_thesis`` = (K2 + Dm)_e (Q)_e (see :func:`tracking_conditions`).
    """

    delta1: np.ndarray
    delta2: np.ndarray
    delta3: np.ndarray
    margin_16: np.ndarray
    KD_Q: float
    KD_Q_thesis: float
    W2_max: float
    W2_max_eig: float
    W2_bound_thesis: float
    margin_17: float
    details: dict = field(default_factory=dict)

    @property
    def satisfied(self) -> bool:
        """True when both conditions hold: ``margin_16`` > 0 on every joint (5.4.16) and ``margin_17`` > 0
        (5.4.17)."""
        return bool(np.all(self.margin_16 > 0) and self.margin_17 > 0)


def tracking_conditions(model, gains: dict, reference, *, Q=30.0, P=None, samples: int = 801) -> TrackingConditions:
    """Evaluate (5.4.16)-(5.4.17) (equivalently (5.5.13)-(5.5.14) with Q1 for Q) for ``gains``
    {K1, K2, K3, K4} along ``reference``.

        Δ1 = K1 + (Dm + K4)⁻¹Ks,  Δ2 = K3/Ks + 1 + (Dm + K4)⁻¹Ks + (Dm + K4)⁻¹K3,
        Δ3 = K1 + 1 + 2(Dm + K4)⁻¹Ks + (Dm + K4)⁻¹K3;    (5.4.16): Δ1Δ2 > Δ3²/4;
        (5.4.17): (K2 + D)_e (Q)_e > (W2)_E² / 4.

    The 5.7 figures: (K2 + D)_e(Q)_e = 1528.8 is (50 + 0.96)·30, i.e. with Dm2 for D (the link damping
    gives (50 + 3.154)·30 = 1594.6); (W2)_E = 62.93 is the triangle-inequality bound
    ‖M‖max·K1 + ‖C‖/‖q̇‖ · ‖q̇1d‖max + K2 = 4.24 + 1.64·‖(2.44, 4.71)‖ + 50, with 5.7's printed M, C
    bounds and quoted peak velocities (returned as ``W2_bound_thesis``), not the maximum along the path.
    """
    missing = {"K1", "K2", "K3", "K4"} - set(gains)
    if missing:
        raise ConfigError(f"gains needs K1, K2, K3, K4; missing {sorted(missing)}")
    K1, K2 = gain(gains["K1"], model, "K1"), gain(gains["K2"], model, "K2")
    K3, K4 = gain(gains["K3"], model, "K3"), gain(gains["K4"], model, "K4")
    Qv = gain(Q, model, "Q")
    Ks, Dm = model.stiffness, model.motor_damping
    links = LinkModel(model, P)
    a = Ks / (Dm + K4)
    d1 = K1 + a
    d2 = K3 / Ks + 1 + a + K3 / (Dm + K4)
    d3 = K1 + 1 + 2 * a + K3 / (Dm + K4)
    margin16 = d1 * d2 - d3**2 / 4
    KD = float(np.min(K2 + links.D))
    Qe = float(np.min(Qv))
    ts = np.linspace(0.0, reference.duration, samples)
    w2n = w2e = 0.0
    Mmax = Cmax = vmax = 0.0
    for t in ts:
        r = reference(float(t))
        M = links.mass(r.q)
        C = links.coriolis(r.q, r.dq)
        W2 = M * K1[None, :] + C - np.diag(K2)
        w2n = max(w2n, float(np.linalg.norm(W2, 2)))
        w2e = max(w2e, float(np.abs(np.linalg.eigvals(W2)).max()))
        Mmax = max(Mmax, float(np.linalg.eigvalsh(M).max()))
        nv = float(np.linalg.norm(r.dq))
        vmax = max(vmax, nv)
        if nv > 0:
            Cmax = max(Cmax, float(np.linalg.norm(C, 2)) / nv)
    bound_thesis = 4.24 * float(np.max(K1)) + 1.64 * float(np.hypot(2.44, 4.71)) + float(np.max(K2))
    return TrackingConditions(
        delta1=d1, delta2=d2, delta3=d3, margin_16=margin16, KD_Q=KD * Qe,
        KD_Q_thesis=float(np.min(K2 + Dm)) * Qe, W2_max=w2n, W2_max_eig=w2e, W2_bound_thesis=bound_thesis,
        margin_17=KD * Qe - w2n**2 / 4,
        details={"M_max_eig": Mmax, "C_per_velocity": Cmax, "max_speed": vmax,
                 "W2_bound_along_path": Mmax * float(np.max(K1)) + Cmax * vmax + float(np.max(K2))},
    )


def lyapunov_along(result, plant, law) -> np.ndarray:
    """The true Lyapunov function (5.4.18) along a run of an observer law (uses the plant's truth):
    V = ½{s_qᵀMs_q + x̃2ᵀMx̃2 + e_kθᵀ(Dm + K4)e_kθ + (e_q - e_kθ)ᵀKs(e_q - e_kθ)}, with
    s_q = q̇1 - q̇1d + K1 e_q, x̃2 = q̇1 - x̂2 and e_kθ = q2 - Ks⁻¹θd (θd logged by the law)."""
    n = plant.n
    X, R = result.x, result.ref
    th, v1h = result.internals["theta_d"], result.internals["v1_hat"]
    Ks, K1 = plant.stiffness, law.K1
    out = np.empty(len(X))
    for k in range(len(X)):
        q1, v1, q2 = X[k, :n], X[k, n:2 * n], X[k, 2 * n:3 * n]
        e = q1 - R["q"][k]
        s = v1 - R["dq"][k] + K1 * e
        x2t = v1 - v1h[k]
        ek = q2 - th[k] / Ks
        M = plant.arm.M(q1)
        out[k] = 0.5 * (s @ M @ s + x2t @ M @ x2t + ek @ ((plant.motor_damping + law.K4) * ek)
                        + (e - ek) @ (Ks * (e - ek)))
    return out
