"""The L2-gain experiment of Lemma 6.3.1 on a rigid arm: a continuous-time check of a rigid H∞/H2 design.

:func:`l2_gain_run` integrates the rigid closed loop by the simulator's classical RK4
(:func:`flexarm.sim.loop.rk4`, the law evaluated at every stage: the property is a continuous-time one)
along the reference tabulated by the simulator's :func:`flexarm.sim.kernel.tabulate_reference`, and
accumulates the integrals of the dissipation inequality of Lemma 6.3.1.
"""

from __future__ import annotations

import numpy as np

from flexarm.signals import ReferenceSample
from flexarm.sim.kernel import tabulate_reference
from flexarm.sim.loop import rk4
from flexarm.sim.result import REF_KEYS


def l2_gain_run(arm, law, reference, *, duration: float, step: float, disturbance=None, e0=None, de0=None) -> dict:
    """Continuous-time check of the L2-gain property of Lemma 6.3.1 on a rigid arm.

    Integrates M q̈ + C q̇ + G + D q̇ = τ(q, q̇, t) + d(t, q, q̇, e_l) by classical RK4 of step ``step`` [s]
    (:func:`flexarm.sim.loop.rk4`; the law evaluated at every stage, no sampling), with the truth ``arm`` (a
    :class:`~flexarm.dynamics.RigidArm`, its own damping) and ``law`` a
    :class:`~flexarm.control.hinf.RigidHinf` / ``RigidH2``, and accumulates along the run

    * ``int_z2`` = ∫ (e_lᵀ Q e_l + Uᵀ R U) dt,  U = -R⁻¹T2 e_l,
    * ``int_d2`` = ∫ ‖d1‖² dt with d1 = M0 T2 ė_l + C0 T2 e_l - U the lumped disturbance of (6.3.13)
      (external torque, parameter mismatch and the δ terms, all of it; M0, C0 where the law takes them),
    * ``V0``, ``VT`` = V of (6.3.15) at both ends.

    The lemma says int_z2 ≤ γ² int_d2 + 2 V0 - 2 VT, with equality for the worst case d1 = γ⁻²T2 e_l; more
    sharply, when the design solves (6.3.18) the dissipation *identity*
    int_z2 + γ² ∫‖d1 - d1*‖² = γ² int_d2 + 2 V0 - 2 VT holds for every disturbance (``identity_ratio`` = 1).

    Parameters
    ----------
    arm : RigidArm
        The truth (n joints).
    law : RigidHinf or RigidH2
        The rigid law (its ``design``, ``arm``, ``evaluate_at``, ``torque``).
    reference : Reference
        q1d(t) with ``duration`` >= ``duration``.
    duration, step : float
        Integrated time and RK4 step [s] (``round(duration / step)`` steps).
    disturbance : callable, optional
        ``disturbance(t, q, v, e, de, law)`` -> external torque (n,) [N m]; default zero.
    e0, de0 : (n,), optional
        Initial error [rad, rad/s] (default zero).

    Returns
    -------
    dict
        ``gamma``, ``int_z2``, ``int_d2``, ``int_dev2``, ``V0``, ``VT``, ``bound``, the ``ratio`` int_z2 /
        (γ² int_d2 + 2V0 - 2VT) (≤ 1), ``identity_ratio`` (= 1 up to the integration error), the
        ``final_error`` (n,) [rad] and the ``duration`` [s].
    """
    d = law.design
    n = arm.n
    T21, T22, Rm = d.T21, d.T22, d.R
    Rinv = d.Rinv
    disturbance = disturbance or (lambda t, q, v, e, de, law: np.zeros(n))

    def where(q, v, r):
        return (r.q, r.dq) if law.evaluate_at == "reference" else (q, v)

    steps = round(duration / step)
    half = step / 2
    grid = np.arange(2 * steps + 1) * half  # RK4 stage times, tabulated once by the simulator's tabulation
    table = tabulate_reference(reference, grid)[0]
    refs = [ReferenceSample(float(t), *(table[key][k] for key in REF_KEYS)) for k, t in enumerate(grid)]

    def rhs(t, x, _u):
        k = round(t / half)  # the stage's row of the tabulated reference
        t = grid[k]
        q, v = x[:n], x[n:2 * n]
        r = refs[k]
        e, de = q - r.q, v - r.dq
        tau = law.torque(q, v, r)
        dist = disturbance(t, q, v, e, de, law)
        a = arm.forward_dynamics(q, v, tau + dist)
        qa, va = where(q, v, r)
        M0 = law_inertia(law, qa)
        C0 = law.arm.C(qa, va)
        w = T21 @ e + T22 @ de
        U = -Rinv @ w
        dw = T21 @ de + T22 @ (a - r.ddq)
        d1 = M0 @ dw + C0 @ w - U
        z2 = float(np.concatenate([e, de]) @ d.Q @ np.concatenate([e, de]) + U @ Rm @ U)
        dev = d1 - (0.0 if d.is_h2 else d.gamma**-2) * w  # d1 - d1*
        return np.concatenate([v, a, [z2, float(d1 @ d1), float(dev @ dev)]])

    def V(k, x):
        q, v = x[:n], x[n:2 * n]
        r = refs[k]
        qa, _ = where(q, v, r)
        return d.storage(law_inertia(law, qa), q - r.q, v - r.dq)

    r0 = refs[0]
    e0 = np.zeros(n) if e0 is None else np.asarray(e0, dtype=float)
    de0 = np.zeros(n) if de0 is None else np.asarray(de0, dtype=float)
    x = np.concatenate([r0.q + e0, r0.dq + de0, [0.0, 0.0, 0.0]])
    V0 = V(0, x)
    x = rk4(rhs, 0.0, x, None, step, steps)
    t = float(grid[-1])
    VT = V(2 * steps, x)
    int_z2, int_d2, int_dev2 = float(x[2 * n]), float(x[2 * n + 1]), float(x[2 * n + 2])
    # H2 (γ = ∞): no attenuation term; the identity is ∫‖z‖² = 2V0 - 2VT when d1 = 0.
    g2 = 0.0 if d.is_h2 else d.gamma**2
    bound = g2 * int_d2 + 2 * V0 - 2 * VT
    r = refs[-1]
    return {"gamma": d.gamma, "int_z2": int_z2, "int_d2": int_d2, "int_dev2": int_dev2, "V0": V0, "VT": VT,
            "bound": bound, "ratio": int_z2 / bound,
            "identity_ratio": (int_z2 + g2 * int_dev2) / bound if not d.is_h2 else int_z2 / bound,
            "final_error": x[:n] - r.q, "duration": t}


def law_inertia(law, q) -> np.ndarray:
    """M0(q) (n, n) [kg m²] as the rigid law uses it: the law's arm's M(q) plus its added rotor inertia
    ``J_add`` (Jm for a FlexibleJointArm model, zero for a RigidArm)."""
    return law.arm.M(q) + law.J_add
