"""Tests of the flexible-joint layer (``flexarm.flexjoint``): Spong's reduced model, thesis ch. 2.

Arms: the thesis's ``one_link`` (Table 2.1) and ``scara2`` (Table 2.2), and two example-robot-data arms
made flexible with :func:`stiffness_for_frequency` (``panda``: 7 revolute joints with gravity;
``kinova``: 6 joints, three of them continuous).

What is checked, and against what:

* the equations of motion (2.2.5)-(2.2.6) from M (CRBA), C (Christoffel), G, and the thesis's own
  hand-written one-link (2.4.5)-(2.4.6) and SCARA (2.4.15)-(2.4.16) equations with Table 2.2;
* energy (P3): dE/dt = q̇2ᵀu - q̇1ᵀDq̇1 - q̇2ᵀDm q̇2 along the vector field and along integrated
  trajectories, and conservation without damping and input (DOP853 and a fixed-step RK4);
* the rigid limit Ks -> ∞ (2.2.7) with M + Jm;
* every linear-in-parameters form (3.2.1), (3.2.3), (4.2.1), (5.2.4)-(5.2.5), and the thesis's
  parameter vectors of sections 3.5 and 5.7;
* modes: the one-link formula, :func:`stiffness_for_frequency`, a numerical linearisation;
* continuous joints (angles unwrapped by design), disturbances, payload, mismatched models,
  Table 6.1, and the validation messages.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import linear_sum_assignment

import flexarm as fa
from flexarm.errors import ConfigError
from flexarm.flexjoint import (
    CoulombFriction,
    FlexibleJointArm,
    TorqueDisturbance,
    motor_regressor,
    stiffness_for_frequency,
    stiffness_regressor,
    thesis,
)

ARMS = ("one_link", "scara2", "panda", "kinova")
SEEDS = st.integers(min_value=0, max_value=2**32 - 1)
FAST = settings(deadline=None, max_examples=15)

# Thesis values typed in from the text (not taken from flexarm.flexjoint.thesis, so that a wrong table
# in the module would show).
TABLE_2_1 = {"Ks": 8208.7, "Ja": 0.618, "Da": 0.22, "Jm": 0.45, "Dm": 5.62}
TABLE_2_2 = {"m": (14.9, 12.04), "l1": 0.435, "lc": (0.0738, 0.2115), "D": (3.154, 3.154),
             "Jm": (1.8, 0.45), "Dm": (3.91, 0.96), "Ks": (9.1e4, 1.73e4)}


# --------------------------------------------------------------------------------------------- fixtures
@functools.cache
def load(name: str) -> fa.RigidArm:
    """Each arm is loaded once (cached arms are shared: never mutate them)."""
    return fa.load(name)


@functools.cache
def plant(name: str) -> FlexibleJointArm:
    """The thesis sets for the thesis arms; a 60 rad/s lowest joint mode for the URDF arms."""
    if name == "one_link":
        return thesis.one_link()
    if name == "scara2":
        return thesis.scara2()
    arm = load(name)
    return FlexibleJointArm(arm, stiffness=stiffness_for_frequency(arm, 60.0, 0.5), rotor_inertia=0.5,
                            motor_damping=1.0)


@functools.cache
def undamped(name: str) -> FlexibleJointArm:
    return plant(name).replace(link_damping=0.0, motor_damping=0.0)


@pytest.fixture(scope="module", params=ARMS)
def fj(request) -> FlexibleJointArm:
    return plant(request.param)


def random_state(fj: FlexibleJointArm, rng: np.random.Generator, *, torque: float = 5.0, speed: float = 1.0):
    """x = (q1, v1, q2, v2) with spring torques of order ``torque`` [N m] and velocities of order ``speed``."""
    n = fj.n
    q1 = fj.arm.random_configuration(rng)
    q2 = q1 + torque * rng.standard_normal(n) / fj.Ks
    return np.concatenate([q1, speed * rng.standard_normal(n), q2, speed * rng.standard_normal(n)])


def d_dt_along(fun, x, f, h):
    """d/ds fun(x + s f) at s = 0 by the fourth-order central difference (error O(h⁴))."""
    return (-fun(x + 2 * h * f) + 8 * fun(x + h * f) - 8 * fun(x - h * f) + fun(x - 2 * h * f)) / (12 * h)


def smooth_input(fj: FlexibleJointArm, rng: np.random.Generator, offset, amplitude: float = 3.0):
    """u(t) = offset + a sum of two random sinusoids per joint [N m]."""
    n = fj.n
    amp, w, ph = amplitude * rng.standard_normal((2, n)), rng.uniform(2.0, 20.0, (2, n)), rng.uniform(0, 6.3, (2, n))

    def u(t):
        return offset + (amp * np.sin(w * t + ph)).sum(axis=0)

    return u


def rk4(f, x0, h, steps):
    """Plain fixed-step classical Runge-Kutta; returns the states (steps + 1, len(x0))."""
    xs = np.empty((steps + 1, len(x0)))
    xs[0] = x = np.array(x0, dtype=float)
    for k in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs[k + 1] = x
    return xs


def matched_distance(a, b) -> float:
    """max |a_i - b_π(i)| over the best one-to-one matching of two sets of complex numbers."""
    cost = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


# --------------------------------------------------------------------------------------------- (2.2.5)-(2.2.6)
@FAST
@given(seed=SEEDS)
@pytest.mark.parametrize("name", ARMS)
def test_accelerations_solve_2_2_5_and_2_2_6(name, seed):
    """ABA-based accelerations satisfy M q̈1 + C q̇1 + G + D q̇1 + Ks(q1 - q2) = 0 and
    Jm q̈2 + Dm q̇2 + Ks(q2 - q1) = u with M, C, G formed independently (CRBA, Coriolis matrix)."""
    fj, rng = plant(name), np.random.default_rng(seed)
    x, u = random_state(fj, rng), 5.0 * rng.standard_normal(fj.n)
    q1, v1, q2, v2 = fj.split(x)
    a1, a2 = fj.accelerations(0.0, q1, v1, q2, v2, u)
    arm = fj.arm
    terms1 = [arm.M(q1) @ a1, arm.C(q1, v1) @ v1, arm.G(q1), fj.D * v1, fj.Ks * (q1 - q2)]
    terms2 = [fj.Jm * a2, fj.Dm * v2, fj.Ks * (q2 - q1), -u]
    for terms in (terms1, terms2):
        scale = np.sum(np.abs(terms), axis=0) + 1e-300
        assert np.all(np.abs(np.sum(terms, axis=0)) <= 1e-9 * scale)
    np.testing.assert_array_equal(fj.dynamics(x, u), np.concatenate([v1, a1, v2, a2]))


@FAST
@given(seed=SEEDS)
@pytest.mark.parametrize("name", ARMS)
def test_vector_field_equals_dynamics(name, seed):
    """The integrator's lean ``vector_field`` (ABA straight away) and ``dynamics`` agree; kinova
    (continuous joints) takes the general path."""
    fj, rng = plant(name), np.random.default_rng(seed)
    x, u = random_state(fj, rng), 5.0 * rng.standard_normal(fj.n)
    f = fj.vector_field()
    np.testing.assert_allclose(f(0.3, x, u), fj.dynamics(x, u, 0.3), rtol=1e-13, atol=1e-12)
    assert f(0.3, x, u) is not f(0.3, x, u)  # a fresh array per call


def test_model_does_not_alias_caller_arrays():
    """Validated parameters are copies: mutating the array given to the constructor afterwards (or the
    shared arm's damping) does not change the frozen model (before the fix: fj.Ks became -5)."""
    arm = fa.load("scara2")  # a private arm: its damping is mutated below
    Ks, Jm = np.array([1e4, 2e4]), np.array([0.5, 0.6])
    fj = FlexibleJointArm(arm, stiffness=Ks, rotor_inertia=Jm)
    Ks[1], Jm[0], arm.damping[0] = -5.0, 0.0, 99.0
    np.testing.assert_array_equal(fj.Ks, [1e4, 2e4])
    np.testing.assert_array_equal(fj.Jm, [0.5, 0.6])
    assert fj.D[0] == 3.154


def test_static_equilibrium_state(fj):
    """fj.state(q1) puts q2 at q1 + Ks⁻¹G(q1): at rest with u = G(q1) nothing accelerates."""
    q1 = fj.arm.random_configuration(np.random.default_rng(7))
    x = fj.state(q1)
    np.testing.assert_allclose(x[2 * fj.n:3 * fj.n], q1 + fj.arm.G(q1) / fj.Ks, rtol=0, atol=1e-15)
    f = fj.dynamics(x, fj.arm.G(q1))
    accel_scale = np.abs(fj.arm.G(q1)).max() / np.diag(fj.arm.M(q1)).min() + 1.0
    assert np.abs(f).max() <= 1e-10 * accel_scale


# --------------------------------------------------------------------------------------------- energy (P3)
@settings(deadline=None, max_examples=25)
@given(seed=SEEDS)
@pytest.mark.parametrize("name", ARMS)
def test_energy_balance_along_vector_field(name, seed):
    """dE/dt = ∇E·f(x, u) = q̇2ᵀu - q̇1ᵀDq̇1 - q̇2ᵀDm q̇2 at random states and inputs (P3).

    dE/dt is the derivative of fj.energy along the straight line x + s f(x, u), by a fourth-order
    central difference with s-step h = 10⁻²/|λ|max (truncation O((h|λ|)⁴) ~ 1e-8, rounding
    ~ 1e-16 E/h). Tolerance 1e-6 relative to the sum of the magnitudes of the power terms
    |q̇2ᵀu| + q̇1ᵀDq̇1 + q̇2ᵀDm q̇2 + |(q̇1 - q̇2)ᵀKs(q1 - q2)| (the last is the spring power, which
    is exchanged internally and cancels in the balance). Measured over 200 states per arm: ≤ 1.5e-10.
    """
    fj, rng = plant(name), np.random.default_rng(seed)
    x, u = random_state(fj, rng), 5.0 * rng.standard_normal(fj.n)
    q1, v1, q2, v2 = fj.split(x)
    f = fj.dynamics(x, u)
    dE = d_dt_along(fj.energy, x, f, 1e-2 / fj.modes().fastest)
    P = fj.power_balance(x, u)
    np.testing.assert_allclose(P, v2 @ u - v1 @ (fj.D * v1) - v2 @ (fj.Dm * v2), rtol=1e-14)
    scale = abs(v2 @ u) + v1 @ (fj.D * v1) + v2 @ (fj.Dm * v2) + abs((v1 - v2) @ (fj.Ks * (q1 - q2)))
    assert abs(dE - P) <= 1e-6 * scale, (dE, P, abs(dE - P) / scale)


@pytest.mark.parametrize("name", ARMS)
def test_energy_balance_along_trajectory(name):
    """E(t) - E(0) = ∫ P dt along a DOP853 trajectory under a smooth random u(t) (P3, integral form).

    The supplied work W(t) = ∫ power_balance dt is integrated as an extra state; ∫(|q̇2ᵀu| + dissipation)dt
    as another, for the scale (2-3 J here). Tolerance 1e-6 of that scale (integrator at rtol 1e-11).
    Measured: 1e-14 .. 8e-13.
    """
    fj, rng = plant(name), np.random.default_rng(11)
    n = fj.n
    q0 = fj.arm.random_configuration(rng)
    x0 = fj.state(q0, v1=rng.standard_normal(n))
    x0[3 * n:] = x0[n:2 * n]
    u = smooth_input(fj, rng, offset=fj.arm.G(q0))

    def rhs(t, y):
        x = y[:4 * n]
        ut = u(t)
        _, v1, _, v2 = fj.split(x)
        dissipation = v1 @ (fj.D * v1) + v2 @ (fj.Dm * v2)
        return np.concatenate([fj.dynamics(x, ut), [fj.power_balance(x, ut), abs(v2 @ ut) + dissipation]])

    ts = np.linspace(0.0, 0.3, 13)
    sol = solve_ivp(rhs, (0.0, ts[-1]), np.concatenate([x0, [0.0, 0.0]]), method="DOP853", rtol=1e-11,
                    atol=1e-12, t_eval=ts)
    assert sol.success
    E = fj.energy_along(sol.y[:4 * n].T)
    W, scale = sol.y[4 * n], sol.y[4 * n + 1]
    err = np.abs(E - E[0] - W)
    assert scale[-1] > 0.1  # a non-trivial exchange of energy
    assert err.max() <= 1e-6 * scale[-1], err.max() / scale[-1]


def energy_drift(fj: FlexibleJointArm, method: str, duration: float, seed: int = 5) -> float:
    """max |E(t) - E(0)| / max(E_k + E_spring) along an undamped unforced motion."""
    rng = np.random.default_rng(seed)
    x0 = random_state(fj, rng, torque=5.0, speed=1.0)
    if method == "DOP853":
        sol = solve_ivp(lambda t, x: fj.dynamics(x, np.zeros(fj.n)), (0.0, duration), x0, method="DOP853",
                        rtol=1e-11, atol=1e-12, dense_output=True)
        assert sol.success
        X = sol.sol(np.linspace(0.0, duration, 201)).T
    else:
        h = 0.05 / fj.modes().fastest
        steps = int(np.ceil(duration / h))
        X = rk4(lambda x: fj.dynamics(x, np.zeros(fj.n)), x0, duration / steps, steps)
    E = fj.energy_along(X)
    moving = [fj.kinetic_energy(x) + 0.5 * float((x[:fj.n] - x[2 * fj.n:3 * fj.n]) ** 2 @ fj.Ks) for x in X]
    return float(np.abs(E - E[0]).max() / max(moving))


@pytest.mark.parametrize("name", ARMS)
def test_energy_conserved_without_damping_dop853(name):
    """D = Dm = 0, u = 0: DOP853 (rtol 1e-11, atol 1e-12) keeps E to 1e-8 relative over 0.5 s
    (relative to the largest kinetic + spring energy on the way). Measured: one_link 1.5e-10, scara2 2.6e-10,
    panda 5.5e-12, kinova 2.0e-12."""
    drift = energy_drift(undamped(name), "DOP853", 0.5)
    print(f"\n{name}: DOP853 relative energy drift {drift:.2e}")
    assert drift <= 1e-8


@pytest.mark.parametrize("name", ARMS)
def test_energy_conserved_without_damping_rk4(name):
    """D = Dm = 0, u = 0: fixed-step RK4 with h = 0.05/|λ|max from fj.modes().fastest keeps E to 1e-5
    relative over 0.5 s. RK4's energy loss on a mode of frequency ω is ≈ (hω)⁶/72 per step (~2e-10
    here). Measured: one_link 3.8e-7 (its random state puts most energy in the joint mode: 1775 steps ×
    2.2e-10 = 3.9e-7, as predicted), scara2 7.3e-11, panda 1.1e-9, kinova 1.5e-10."""
    drift = energy_drift(undamped(name), "RK4", 0.5)
    print(f"\n{name}: RK4 relative energy drift {drift:.2e}")
    assert drift <= 1e-5


# --------------------------------------------------------------------------------------------- rigid limit
def test_rigid_limit_converges_to_2_2_7_like_one_over_ks():
    """As Ks -> ∞ the link motion tends to (M + Jm) q̈ + C q̇ + G + (D + Dm) q̇ = u (2.2.7).

    Panda (gravity), q2(0) = q1(0) + Ks⁻¹G (static equilibrium, fj.state), u(t) = G(q1(0)) + a 30 rad/s
    sine, horizon 0.05 s. The error in q1 must shrink monotonically, each ×100 in Ks by a factor 50..200
    (∝ 1/Ks). Measured max |Δq1| = 2.33e-5, 1.93e-7, 1.94e-9 rad for Ks = 1e4, 1e6, 1e8 (Ks·err ≈ 0.2).

    Both models by DOP853. The flexible one at rtol 1e-9, atol 1e-11: at Ks = 1e8 panda's fastest joint mode
    is ~1e5 rad/s and the step is stability-limited (~3e4 evaluations, < 1 s); tighter tolerances make the
    solver resolve that mode's O(1e-12) ripple and cost minutes. rtol 1e-10 changes the three errors only
    in their 8th digit, so the integration error is far below the 1.9e-9 being measured.
    """
    arm = load("panda")
    n, Jm, Dm = arm.n, 0.5, 1.0
    q0 = np.array([0.1, -0.5, 0.2, -1.8, 0.1, 1.2, 0.3])
    g0 = arm.G(q0)

    def u(t):
        return g0 + np.sin(30.0 * t) * np.linspace(1.0, 0.3, n)

    def rigid(t, y):
        q, v = y[:n], y[n:]
        rhs = u(t) - arm.C(q, v) @ v - arm.G(q) - (arm.damping + Dm) * v
        return np.concatenate([v, np.linalg.solve(arm.M(q) + np.diag(np.full(n, Jm)), rhs)])

    T = 0.05
    ref = solve_ivp(rigid, (0.0, T), np.concatenate([q0, np.zeros(n)]), method="DOP853", rtol=1e-13, atol=1e-14)
    errors = []
    for Ks in (1e4, 1e6, 1e8):
        fj = FlexibleJointArm(arm, stiffness=Ks, rotor_inertia=Jm, motor_damping=Dm)
        sol = solve_ivp(lambda t, x, fj=fj: fj.dynamics(x, u(t)), (0.0, T), fj.state(q0), method="DOP853",
                        rtol=1e-9, atol=1e-11)
        assert sol.success
        errors.append(float(np.abs(sol.y[:n, -1] - ref.y[:n, -1]).max()))
    print(f"\nrigid limit max|q1 - q1_rigid| at T={T}: " + ", ".join(f"{e:.3e}" for e in errors))
    assert errors[0] > errors[1] > errors[2]
    for big, small in itertools.pairwise(errors):
        assert 50.0 <= big / small <= 200.0
    assert errors[0] < 1e-3


# --------------------------------------------------------------------------------------------- thesis equations
@FAST
@given(seed=SEEDS)
def test_one_link_equals_2_4_5_and_2_4_6(seed):
    """Ja q̈1 + Da q̇1 + Ks(q1 - q2) = 0, Jm q̈2 + Dm q̇2 + Ks(q2 - q1) = u with Table 2.1 (no gravity)."""
    fj, rng, t = thesis.one_link(), np.random.default_rng(seed), TABLE_2_1
    x, u = random_state(fj, rng), 10.0 * rng.standard_normal(1)
    q1, v1, q2, v2 = fj.split(x)
    a1 = (-t["Da"] * v1 - t["Ks"] * (q1 - q2)) / t["Ja"]
    a2 = (u - t["Dm"] * v2 - t["Ks"] * (q2 - q1)) / t["Jm"]
    np.testing.assert_allclose(fj.dynamics(x, u), np.concatenate([v1, a1, v2, a2]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fj.arm.M(q1), [[t["Ja"]]], rtol=1e-14)
    assert fj.arm.G(q1) == pytest.approx([0.0], abs=1e-14)


def scara_M_C(q1, v1, lc_in_m11=None):
    """M and C of (2.4.15) with Table 2.2; M11 with lc2² (Lagrangian), or the printed slip (lc1²)."""
    (m1, m2), l1, (lc1, lc2) = TABLE_2_2["m"], TABLE_2_2["l1"], TABLE_2_2["lc"]
    c, s = np.cos(q1[1]), np.sin(q1[1])
    lc = lc2 if lc_in_m11 is None else lc_in_m11
    M = np.array([[m1 * lc1**2 + m2 * (l1**2 + lc**2 + 2 * l1 * lc2 * c), m2 * (lc2**2 + l1 * lc2 * c)],
                  [m2 * (lc2**2 + l1 * lc2 * c), m2 * lc2**2]])
    h = m2 * l1 * lc2 * s
    C = np.array([[-h * v1[1], -h * v1[0] - h * v1[1]], [h * v1[0], 0.0]])
    return M, C


@FAST
@given(seed=SEEDS)
def test_scara2_equals_2_4_15_and_2_4_16(seed):
    """thesis.scara2() is (2.4.15)-(2.4.16) with Table 2.2 (M11 with lc2², see THESIS_NOTES)."""
    fj, rng, t = thesis.scara2(), np.random.default_rng(seed), TABLE_2_2
    x, u = random_state(fj, rng, torque=50.0), 20.0 * rng.standard_normal(2)
    q1, v1, q2, v2 = fj.split(x)
    M, C = scara_M_C(q1, v1)
    np.testing.assert_allclose(fj.arm.M(q1), M, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(fj.arm.C(q1, v1), C, rtol=1e-12, atol=1e-12)
    Ks, D, Jm, Dm = (np.array(t[k]) for k in ("Ks", "D", "Jm", "Dm"))
    a1 = np.linalg.solve(M, -C @ v1 - D * v1 - Ks * (q1 - q2))
    a2 = (u - Dm * v2 - Ks * (q2 - q1)) / Jm
    np.testing.assert_allclose(fj.dynamics(x, u), np.concatenate([v1, a1, v2, a2]), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(fj.arm.G(q1), 0.0, atol=1e-14)


def test_scara2_printed_m11_is_the_lc1_slip():
    """The print of (2.4.15) has lc1² in M11; the model (and the Lagrangian (2.4.11)) has lc2²."""
    q1, v1 = np.array([0.2, 0.9]), np.zeros(2)
    M_printed, _ = scara_M_C(q1, v1, lc_in_m11=TABLE_2_2["lc"][0])
    M = thesis.scara2().arm.M(q1)
    assert abs(M[0, 0] - M_printed[0, 0]) == pytest.approx(12.04 * (0.2115**2 - 0.0738**2), rel=1e-10)
    # Table 2.2 numbers: M11 = 2.898 + 2.215 cos q12 (not the 2.43 + 2.17 cos q12 printed in 5.7)
    M0, Mpi = thesis.scara2().arm.M([0.0, 0.0]), thesis.scara2().arm.M([0.0, np.pi])
    assert (M0[0, 0] + Mpi[0, 0]) / 2 == pytest.approx(2.898, abs=1e-3)
    assert (M0[0, 0] - Mpi[0, 0]) / 2 == pytest.approx(2.215, abs=1e-3)


# --------------------------------------------------------------------------------------------- linear in the parameters
def motion_sample(fj, rng, drop_zero=False):
    """A random state and input, the model's accelerations, and P."""
    x, u = random_state(fj, rng), 5.0 * rng.standard_normal(fj.n)
    q1, v1, q2, v2 = fj.split(x)
    a1, a2 = fj.accelerations(0.0, q1, v1, q2, v2, u)
    return x, u, a1, a2, fj.parameterization(drop_zero=drop_zero)


def assert_rel(value, expected, terms, rtol=1e-9):
    """|value - expected| <= rtol × (sum of the magnitudes of the terms), elementwise."""
    scale = np.asarray(terms) + 1e-300
    err = np.abs(np.asarray(value) - np.asarray(expected))
    assert np.all(err <= rtol * scale), (err / scale).max()


@FAST
@given(seed=SEEDS, drop_zero=st.booleans())
@pytest.mark.parametrize("name", ARMS)
def test_mixed_regressor_reproduces_the_dynamics(name, seed, drop_zero):
    """Y(q, q̇, q̈) P = T = [0; u] along the model's accelerations (3.2.1), 1e-9 relative to Σ|Y_ij P_j|."""
    fj, rng = plant(name), np.random.default_rng(seed)
    x, u, a1, a2, P = motion_sample(fj, rng, drop_zero)
    q1, v1, q2, v2 = fj.split(x)
    Y = fj.mixed_regressor(np.r_[q1, q2], np.r_[v1, v2], np.r_[a1, a2], drop_zero=drop_zero)
    assert Y.shape == (2 * fj.n, P.size)
    assert_rel(Y @ P.values, np.r_[np.zeros(fj.n), u], np.abs(Y) @ np.abs(P.values))
    assert P.values_of(fj) == pytest.approx(P.values, rel=0, abs=0)


@FAST
@given(seed=SEEDS)
@pytest.mark.parametrize("name", ARMS)
def test_slotine_li_mixed_regressor_matches_mixed_form(name, seed):
    """Y_d of (3.2.3): Y(q, q̇; q̇r, q̈r, q_d) P = M1 q̈r + C1(q, q̇) q̇r + G1 + D1 q̇r + K q_d from fj.mixed_form."""
    fj, rng = plant(name), np.random.default_rng(seed)
    n = fj.n
    x = random_state(fj, rng)
    q1, v1, q2, v2 = fj.split(x)
    vr, ar = rng.standard_normal(2 * n), rng.standard_normal(2 * n)
    qd = np.r_[q1, q2] + 0.1 * rng.standard_normal(2 * n)
    P = fj.parameterization()
    Y = fj.mixed_regressor(np.r_[q1, q2], np.r_[v1, v2], ar, v_ref=vr, q_spring=qd)
    mf = fj.mixed_form(q1, v1)
    terms = [mf.M1 @ ar, mf.C1 @ vr, mf.G1, mf.D1 @ vr, mf.K @ qd]
    assert_rel(Y @ P.values, np.sum(terms, axis=0), np.sum(np.abs(terms), axis=0) + np.abs(Y) @ np.abs(P.values))
    # the mixed form's blocks are those of (3.2.1)
    np.testing.assert_array_equal(mf.M1[n:, :n], 0.0)
    np.testing.assert_array_equal(mf.C1[n:], 0.0)
    np.testing.assert_allclose(mf.K, np.block([[np.diag(fj.Ks), -np.diag(fj.Ks)], [-np.diag(fj.Ks), np.diag(fj.Ks)]]))


@FAST
@given(seed=SEEDS, drop_zero=st.booleans())
@pytest.mark.parametrize("name", ARMS)
def test_link_stiffness_and_motor_regressors(name, seed, drop_zero):
    """(4.2.1) piece by piece: Y_1 [π_b; D] = M a + C(q1, q̇1) v_ref + G + D v_ref;
    Y_k1 Ks = Ks(q1 - q2), Y_k2 = -Y_k1; Y_2 [Jm; Dm] = Jm q̈2 + Dm q̇2."""
    fj, rng = plant(name), np.random.default_rng(seed)
    n = fj.n
    x, u, a1, a2, P = motion_sample(fj, rng, drop_zero)
    q1, v1, q2, v2 = fj.split(x)
    arm, vr = fj.arm, rng.standard_normal(n)
    link = P.values[P.index(["link"])]
    for v_ref in (None, vr):
        w = v1 if v_ref is None else v_ref
        Y1 = fj.link_regressor(q1, v1, a1, v_ref, drop_zero=drop_zero)
        terms = [arm.M(q1) @ a1, arm.C(q1, v1) @ w, arm.G(q1), fj.D * w]
        assert_rel(Y1 @ link, np.sum(terms, axis=0), np.abs(Y1) @ np.abs(link))
    Yk = stiffness_regressor(q1, q2)
    np.testing.assert_allclose(Yk @ P.values[P.index(["stiffness"])], fj.Ks * (q1 - q2), rtol=1e-14)
    Y2 = motor_regressor(v2, a2)
    np.testing.assert_allclose(Y2 @ P.values[P.index(["motor"])], fj.Jm * a2 + fj.Dm * v2, rtol=1e-13)
    # the motor rows of (4.2.1) add up to u along the motion
    assert_rel(Y2 @ P.values[P.index(["motor"])] - Yk @ fj.Ks, u, np.abs(fj.Jm * a2) + np.abs(fj.Dm * v2)
               + np.abs(fj.Ks * (q1 - q2)))


@FAST
@given(seed=SEEDS)
@pytest.mark.parametrize("name", ARMS)
def test_theta_form_and_link_position_from_motor(name, seed):
    """(5.2.4)-(5.2.5) with θ = Ks q2 vanish along the model; (5.2.5) solved for q1 gives q1 back."""
    fj, rng = plant(name), np.random.default_rng(seed)
    x, u, a1, a2, _ = motion_sample(fj, rng)
    q1, v1, q2, v2 = fj.split(x)
    np.testing.assert_array_equal(fj.theta(q2), fj.Ks * q2)
    link, motor = fj.theta_form_residuals(q1, v1, a1, fj.Ks * q2, fj.Ks * v2, fj.Ks * a2, u)
    scale = np.abs(fj.Ks * q1) + np.abs(fj.Ks * q2) + np.abs(u) + 1.0
    assert np.all(np.abs(link) <= 1e-9 * scale) and np.all(np.abs(motor) <= 1e-9 * scale)
    q1_back = fj.link_position_from_motor(q2, v2, a2, u)
    np.testing.assert_allclose(q1_back, q1, rtol=0, atol=1e-9 * (1 + np.abs(q1).max()))


def test_one_link_parameterisation_is_section_3_5():
    """P = [Ks, J1, D1, J2, D2] = [8208.7, 0.618, 0.22, 0.45, 5.62]; the regressor is the printed
    Y = [[-v, q̈1, q̇1, 0, 0], [v, 0, 0, q̈2, q̇2]], v = q2 - q1; P_u = [Ks, J1, D1] (Remark 3.3.1)."""
    fj, t = thesis.one_link(), TABLE_2_1
    P = fj.parameterization(drop_zero=True)
    assert P.names == ("Ks1", "ZZ1", "D1", "Jm1", "Dm1")
    assert P.groups == ("stiffness", "link", "link", "motor", "motor")
    np.testing.assert_allclose(P.values, [t["Ks"], t["Ja"], t["Da"], t["Jm"], t["Dm"]], rtol=1e-12)
    known, unknown = P.split(["stiffness", "link"])
    np.testing.assert_allclose(P.values[unknown], [t["Ks"], t["Ja"], t["Da"]], rtol=1e-12)
    np.testing.assert_allclose(P.values[known], [t["Jm"], t["Dm"]])
    q, v, a = np.array([0.3, 0.31]), np.array([1.2, -0.4]), np.array([2.0, 5.0])
    vq = q[1] - q[0]
    Y_printed = np.array([[-vq, a[0], v[0], 0, 0], [vq, 0, 0, a[1], v[1]]])
    np.testing.assert_allclose(fj.mixed_regressor(q, v, a, drop_zero=True), Y_printed, rtol=1e-14, atol=1e-15)
    # Y_d of section 3.5: v_d = q2d - q1d, rows use q̈r, q̇r
    qd, vr, ar = np.array([0.1, 0.12]), np.array([0.7, 0.8]), np.array([3.0, -1.0])
    Yd_printed = np.array([[-(qd[1] - qd[0]), ar[0], vr[0], 0, 0], [qd[1] - qd[0], 0, 0, ar[1], vr[1]]])
    Yd = fj.mixed_regressor(q, v, ar, v_ref=vr, q_spring=qd, drop_zero=True)
    np.testing.assert_allclose(Yd, Yd_printed, rtol=1e-14, atol=1e-15)


def test_scara2_parameterisation_is_section_5_7():
    """drop_zero: the link part is P1 = m1 lc1² + m2 l1² = 2.359, MX2 = m2 lc2 (P3 = l1 MX2 = 1.108),
    P2 = m2 lc2² = 0.539, then D1, D2: 5 parameters."""
    fj = thesis.scara2()
    P = fj.parameterization(drop_zero=True)
    link = P.index(["link"])
    assert [P.names[i] for i in link] == ["ZZ1R", "MX2", "ZZ2", "D1", "D2"]
    p1, mx2, p2, d1, d2 = P.values[link]
    (m1, m2), l1, (lc1, lc2) = TABLE_2_2["m"], TABLE_2_2["l1"], TABLE_2_2["lc"]
    assert p1 == pytest.approx(m1 * lc1**2 + m2 * l1**2, rel=1e-10) and p1 == pytest.approx(2.359, abs=5e-4)
    assert p2 == pytest.approx(m2 * lc2**2, rel=1e-10) and p2 == pytest.approx(0.539, abs=5e-4)
    assert l1 * mx2 == pytest.approx(m2 * l1 * lc2, rel=1e-10) and l1 * mx2 == pytest.approx(1.108, abs=5e-4)
    assert (d1, d2) == (3.154, 3.154)
    assert P.size == 2 + 5 + 4
    # without drop_zero the structurally-zero-in-this-URDF MY2 is kept (value 0)
    assert "MY2" in fj.parameterization().names


# --------------------------------------------------------------------------------------------- modes
def test_one_link_joint_frequency():
    """ω = sqrt(Ks (1/Ja + 1/Jm)) = 177.55 rad/s (Table 2.1)."""
    t = TABLE_2_1
    w = np.sqrt(t["Ks"] * (1 / t["Ja"] + 1 / t["Jm"]))
    m = thesis.one_link().modes()
    assert m.joint_frequencies == pytest.approx([w], rel=1e-12)
    assert w == pytest.approx(177.55, abs=0.01)
    assert abs(m.frequencies[0]) <= 1e-4  # the rigid-body mode (no gravity; ω² = 0 up to rounding)


@pytest.mark.parametrize("name", ["scara2", "panda", "kinova"])
@pytest.mark.parametrize("target", [25.0, 60.0])
def test_stiffness_for_frequency_hits_target(name, target):
    """Lowest joint-mode frequency = target to 1e-8 relative (measured ≤ 3.4e-11)."""
    arm = load(name)
    Ks = stiffness_for_frequency(arm, target, 0.5)
    fj = FlexibleJointArm(arm, stiffness=Ks, rotor_inertia=0.5)
    assert fj.modes().lowest_joint_frequency == pytest.approx(target, rel=1e-8)
    assert np.all(Ks > 0)


@pytest.mark.parametrize("where", ["neutral", "random"])
def test_modes_agree_with_numerical_linearisation(fj, where):
    """Eigenvalues of a central-difference Jacobian of fj.dynamics at the static equilibrium (u = G(q1))
    equal fj.modes(q1).eigenvalues to 1e-6 of |λ|max (measured ≤ 7e-11)."""
    q1 = fj.arm.neutral() if where == "neutral" else fj.arm.random_configuration(np.random.default_rng(3))
    x0, u0, N = fj.state(q1), fj.arm.G(q1), 4 * fj.n
    J = np.empty((N, N))
    for i in range(N):
        e = np.zeros(N)
        e[i] = 1e-6
        J[:, i] = (fj.dynamics(x0 + e, u0) - fj.dynamics(x0 - e, u0)) / 2e-6
    m = fj.modes(q1)
    assert m.eigenvalues.shape == (N,)
    assert matched_distance(np.linalg.eigvals(J), m.eigenvalues) <= 1e-6 * m.fastest
    assert m.fastest == pytest.approx(np.abs(m.eigenvalues).max())
    assert np.all(np.diff(m.frequencies) >= 0)


# --------------------------------------------------------------------------------------------- continuous joints
def test_kinova_has_continuous_joints():
    assert load("kinova").joint_kinds.count("continuous") == 3


@FAST
@given(seed=SEEDS, turns=st.integers(-2, 2).filter(bool))
def test_kinova_full_turn_of_link_and_motor_changes_nothing(seed, turns):
    """Shifting q1 and q2 of a continuous joint together by 2πk leaves ẋ and E unchanged."""
    fj, rng = plant("kinova"), np.random.default_rng(seed)
    n = fj.n
    x, u = random_state(fj, rng), rng.standard_normal(n)
    for j in (i for i, k in enumerate(fj.arm.joint_kinds) if k == "continuous"):
        y = x.copy()
        y[j] += 2 * np.pi * turns
        y[2 * n + j] += 2 * np.pi * turns
        f, g = fj.dynamics(x, u), fj.dynamics(y, u)
        np.testing.assert_allclose(g[:n], f[:n], rtol=0, atol=1e-15)
        assert np.abs(g - f).max() <= 1e-9 * (np.abs(f).max() + 1.0)
        assert fj.energy(y) == pytest.approx(fj.energy(x), rel=1e-10, abs=1e-10)


def test_kinova_unwrapped_deflection_stores_energy():
    """q1 - q2 = 2π on a continuous joint is a spring wound by one turn: ½Ks(2π)², torque Ks·2π."""
    fj = plant("kinova")
    n = fj.n
    q1 = fj.arm.random_configuration(np.random.default_rng(0))
    for j in (i for i, k in enumerate(fj.arm.joint_kinds) if k == "continuous"):
        q2 = q1.copy()
        q2[j] -= 2 * np.pi
        x = fj.state(q1, q2=q2)
        spring = fj.potential_energy(x) - fj.arm.potential_energy(q1)
        assert spring == pytest.approx(0.5 * fj.Ks[j] * (2 * np.pi) ** 2, rel=1e-12)
        a2 = fj.dynamics(x, np.zeros(n))[3 * n:]
        a2_ref = fj.dynamics(fj.state(q1, q2=q1), np.zeros(n))[3 * n:]
        assert a2[j] - a2_ref[j] == pytest.approx(fj.Ks[j] * 2 * np.pi / fj.Jm[j], rel=1e-12)
        # the link side feels the same wound spring, although cos/sin of q2 did not change
        a1 = fj.dynamics(x, np.zeros(n))[n:2 * n]
        a1_ref = fj.dynamics(fj.state(q1, q2=q1), np.zeros(n))[n:2 * n]
        tau = np.zeros(n)
        tau[j] = -fj.Ks[j] * 2 * np.pi
        np.testing.assert_allclose(fj.arm.M(q1) @ (a1 - a1_ref), tau, rtol=1e-9, atol=1e-9 * abs(tau[j]))


# --------------------------------------------------------------------------------------------- disturbances
@FAST
@given(seed=SEEDS)
@pytest.mark.parametrize("name", ["scara2", "panda"])
def test_disturbances_enter_the_right_hand_sides(name, seed):
    """Coulomb friction -F_c sgn(q̇) (exact and tanh-smoothed) and torques add to (2.2.5) / (2.2.6)."""
    fj, rng = plant(name), np.random.default_rng(seed)
    n = fj.n
    x, u = random_state(fj, rng), 5.0 * rng.standard_normal(n)
    q1, v1, q2, v2 = fj.split(x)
    a1, a2 = fj.accelerations(0.0, q1, v1, q2, v2, u)
    M = fj.arm.M(q1)
    Fc = rng.uniform(0.1, 2.0, n)
    cases = [
        (CoulombFriction(Fc, side="motor"), None, -Fc * np.sign(v2)),
        (CoulombFriction(Fc, side="motor", smoothing=0.05), None, -Fc * np.tanh(v2 / 0.05)),
        (CoulombFriction(Fc, side="link"), -Fc * np.sign(v1), None),
        (CoulombFriction(Fc, side="link", smoothing=0.05), -Fc * np.tanh(v1 / 0.05), None),
        (TorqueDisturbance(2.0, side="link"), np.full(n, 2.0), None),
        (TorqueDisturbance(lambda t: np.arange(n) * t, side="motor"), None, np.arange(n) * 0.7),
    ]
    for dist, d1, d2 in cases:
        b1, b2 = fj.accelerations(0.7, q1, v1, q2, v2, u, (dist,))
        np.testing.assert_allclose(M @ (b1 - a1), 0.0 if d1 is None else d1, atol=1e-9 * (1 + np.abs(M @ a1).max()))
        np.testing.assert_allclose(fj.Jm * (b2 - a2), 0.0 if d2 is None else d2, atol=1e-9 * (1 + np.abs(u).max()))
    # several at once add up
    both = (CoulombFriction(Fc, side="motor"), TorqueDisturbance(2.0, side="motor"))
    b1, b2 = fj.accelerations(0.0, q1, v1, q2, v2, u, both)
    np.testing.assert_allclose(fj.Jm * (b2 - a2), 2.0 - Fc * np.sign(v2), atol=1e-9 * (1 + np.abs(u).max()))
    np.testing.assert_allclose(b1, a1)


@FAST
@given(seed=SEEDS)
@pytest.mark.parametrize("name", ["scara2", "panda", "kinova"])
def test_power_balance_with_disturbance_power(name, seed):
    """dE/dt = power_balance + q̇1ᵀτ_d1 + q̇2ᵀτ_d2 with smoothed friction on both sides and a torque."""
    fj, rng = plant(name), np.random.default_rng(seed)
    x, u = random_state(fj, rng), 5.0 * rng.standard_normal(fj.n)
    q1, v1, q2, v2 = fj.split(x)
    dist = (CoulombFriction(1.5, side="link", smoothing=0.5), CoulombFriction(0.8, side="motor", smoothing=0.5),
            TorqueDisturbance(lambda t: np.full(fj.n, np.cos(t)), side="link"))
    t = 0.3
    d1 = -1.5 * np.tanh(v1 / 0.5) + np.cos(t)
    d2 = -0.8 * np.tanh(v2 / 0.5)
    f = fj.dynamics(x, u, t=t, disturbances=dist)
    dE = d_dt_along(fj.energy, x, f, 1e-2 / fj.modes().fastest)
    extra = v1 @ d1 + v2 @ d2
    scale = (abs(v2 @ u) + v1 @ (fj.D * v1) + v2 @ (fj.Dm * v2) + abs((v1 - v2) @ (fj.Ks * (q1 - q2)))
             + np.abs(v1 * d1).sum() + np.abs(v2 * d2).sum())
    assert abs(dE - (fj.power_balance(x, u) + extra)) <= 1e-6 * scale
    assert v1 @ (-1.5 * np.tanh(v1 / 0.5)) + v2 @ d2 < 0  # friction only dissipates


def test_disturbance_validation():
    with pytest.raises(ConfigError, match="side must be 'link' or 'motor'"):
        CoulombFriction(1.0, side="rotor")
    with pytest.raises(ConfigError, match="coefficient must be finite and >= 0"):
        CoulombFriction(-1.0)
    with pytest.raises(ConfigError, match="smoothing must be finite and >= 0"):
        CoulombFriction(1.0, smoothing=-0.1)
    with pytest.raises(ConfigError, match="torque must be finite"):
        TorqueDisturbance(np.nan)


@pytest.mark.parametrize(("name", "frame", "com"), [("scara2", "tip", (0.0, 0.0, 0.0)),
                                                    ("panda", "panda_hand_tcp", (0.0, 0.0, 0.0)),
                                                    ("panda", "panda_hand_tcp", (0.03, -0.02, 0.05))])
def test_payload_changes_M_after_at_time_only(name, frame, com):
    """M_loaded = M + m J_pᵀJ_p (J_p: linear Jacobian of the point), G_loaded = G - m J_pᵀ g, only for t ≥ at_time."""
    fj = plant(name)
    loaded = fj.with_payload(frame, 2.0, at_time=0.5, com=com)
    rng = np.random.default_rng(4)
    x, u = random_state(fj, rng), rng.standard_normal(fj.n)
    q1, v1 = x[:fj.n], x[fj.n:2 * fj.n]
    pl = fj.arm.frame_placement(q1, frame)
    J = fj.arm.frame_jacobian(q1, frame)
    r = pl.rotation @ np.asarray(com)
    skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    Jp = J[:3] - skew @ J[3:]  # velocity of the point p_frame + R c
    g = fj.arm.model.gravity.linear
    for t in (0.0, 0.49):
        np.testing.assert_array_equal(loaded.link_arm(t).M(q1), fj.arm.M(q1))
    for t in (0.5, 0.6, 10.0):
        np.testing.assert_allclose(loaded.link_arm(t).M(q1), fj.arm.M(q1) + 2.0 * Jp.T @ Jp, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(loaded.link_arm(t).G(q1), fj.arm.G(q1) - 2.0 * Jp.T @ g, rtol=1e-10, atol=1e-10)
    # the dynamics and the energy switch with it
    np.testing.assert_array_equal(loaded.dynamics(x, u, t=0.4), fj.dynamics(x, u, t=0.4))
    assert not np.allclose(loaded.dynamics(x, u, t=0.6), fj.dynamics(x, u, t=0.6))
    assert loaded.energy(x, 0.4) == fj.energy(x, 0.4)
    assert loaded.kinetic_energy(x, 0.6) - fj.kinetic_energy(x) == pytest.approx(
        0.5 * 2.0 * float((Jp @ v1) @ (Jp @ v1)), rel=1e-9)
    assert loaded.arm is fj.arm  # the plant's own arm is untouched


# --------------------------------------------------------------------------------------------- mismatched models
def body_factors(model: FlexibleJointArm, truth: FlexibleJointArm) -> np.ndarray:
    """Per body: the single factor between the π blocks (asserting it is one factor per body)."""
    a, b = model.arm.pi.reshape(-1, 10), truth.arm.pi.reshape(-1, 10)
    out = []
    for pa, pb in zip(a, b, strict=True):
        nz = np.abs(pb) > 0
        np.testing.assert_array_equal(pa[~nz], 0.0)
        ratio = pa[nz] / pb[nz]
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
        out.append(ratio[0])
    return np.array(out)


@pytest.mark.parametrize("name", ARMS)
def test_perturbed_scales_every_parameter(name):
    fj = plant(name)
    p = fj.perturbed(0.1)
    for attr in ("Ks", "Jm", "D", "Dm"):
        np.testing.assert_allclose(getattr(p, attr), 1.1 * getattr(fj, attr), rtol=1e-15)
    np.testing.assert_allclose(body_factors(p, fj), 1.1, rtol=1e-12)
    # P is linear in the physical parameters: the base parameters scale with them
    P = fj.parameterization()
    np.testing.assert_allclose(P.values_of(p), 1.1 * P.values, rtol=1e-12, atol=1e-15)
    assert p.gear_ratio is None or np.array_equal(p.gear_ratio, fj.gear_ratio)
    # only Ks
    s = fj.perturbed({"stiffness": -0.3})
    np.testing.assert_allclose(s.Ks, 0.7 * fj.Ks, rtol=1e-15)
    for attr in ("Jm", "D", "Dm"):
        np.testing.assert_array_equal(getattr(s, attr), getattr(fj, attr))
    np.testing.assert_array_equal(s.arm.pi, fj.arm.pi)
    # per-joint errors
    e = np.linspace(-0.2, 0.2, fj.n)
    np.testing.assert_allclose(fj.perturbed({"rotor_inertia": e}).Jm, fj.Jm * (1 + e), rtol=1e-15)
    np.testing.assert_allclose(fj.perturbed(0.25, only=["motor_damping"]).Dm, 1.25 * fj.Dm)
    np.testing.assert_array_equal(fj.Ks, plant(name).Ks)  # the truth is untouched


@pytest.mark.parametrize("name", ARMS)
def test_with_uncertainty_is_bounded_and_reproducible(name):
    fj = plant(name)
    a, b, c = fj.with_uncertainty(0.5, seed=3), fj.with_uncertainty(0.5, seed=3), fj.with_uncertainty(0.5, seed=4)
    for attr in ("Ks", "Jm", "D", "Dm"):
        ref = getattr(fj, attr)
        ratio = np.divide(getattr(a, attr), ref, out=np.ones_like(ref), where=ref != 0)
        assert np.all((ratio >= 0.5) & (ratio <= 1.5)), (attr, ratio)
        np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
    f = body_factors(a, fj)
    assert np.all((f >= 0.5) & (f <= 1.5))
    np.testing.assert_array_equal(a.arm.pi, b.arm.pi)
    assert not np.array_equal(a.Ks, c.Ks)
    assert not np.allclose(a.Ks, fj.Ks)


def test_scara2_nominal_is_table_6_1():
    nom, truth = thesis.scara2_nominal(), thesis.scara2()
    np.testing.assert_allclose(nom.arm.pi[0::10], [10.0, 8.0], rtol=1e-14)
    np.testing.assert_allclose(nom.Ks, [1.2e5, 2.3e4])
    np.testing.assert_allclose(nom.Jm, [1.2, 0.3])
    np.testing.assert_allclose(nom.D, [2.0, 2.0])
    np.testing.assert_allclose(nom.Dm, [2.6, 0.64])
    np.testing.assert_allclose(nom.gear_ratio, [100.135, 50.1775])
    # geometry (lengths, centres of mass) as Table 2.2: the first moment over the mass is lc
    np.testing.assert_allclose(nom.arm.pi[1::10] / nom.arm.pi[0::10], TABLE_2_2["lc"], rtol=1e-12)
    np.testing.assert_allclose(nom.arm.frame_position([0.3, -0.4]), truth.arm.frame_position([0.3, -0.4]))
    # M0 of 6.5 from the physical values: 1.926 + 1.472 cos q12 (printed 1.615 + 1.427 cos q12: the lc1²
    # slip of (2.4.15) plus transposed digits; the printed off-diagonal 0.736 cos q12 = half of 1.472)
    M0, Mpi = nom.arm.M([0.0, 0.0]), nom.arm.M([0.0, np.pi])
    assert (M0[0, 0] - Mpi[0, 0]) / 2 == pytest.approx(1.472, abs=1e-3)
    assert (M0[0, 1] - Mpi[0, 1]) / 2 == pytest.approx(0.736, abs=1e-3)
    assert (M0[0, 0] + Mpi[0, 0]) / 2 == pytest.approx(1.926, abs=1e-3)


def test_scara2_bounds_sample_inside():
    bounds, nom = thesis.scara2_bounds(), thesis.scara2_nominal()
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = bounds.sample(nom, rng)
        for key, inside in bounds.contains(s).items():
            assert inside.all(), key
        lo, hi = bounds.interval("mass")
        m = s.arm.pi[0::10]
        assert np.all((m >= lo) & (m <= hi))
        np.testing.assert_allclose(s.arm.pi[1::10] / m, TABLE_2_2["lc"], rtol=1e-12)  # geometry kept
    assert all(v.all() for v in bounds.contains(nom).values())


def test_table_6_1_bounds_do_not_contain_table_2_2_ks2():
    """THESIS_NOTES: 2.3e4 ± 0.5e4 does not contain Table 2.2's Ks2 = 1.73e4. Every other Table 2.2 value
    lies inside, most of them exactly on the upper bound (Table 6.1 is 'truth = nominal + Δ'); before the fix
    in Bounds.contains the rotor inertias were reported outside because 1.2 + 0.6 = 1.7999999999999998."""
    inside = thesis.scara2_bounds().contains(thesis.scara2())
    np.testing.assert_array_equal(inside["stiffness"], [True, False])
    lo, hi = thesis.scara2_bounds().interval("stiffness")
    assert hi[1] == pytest.approx(2.8e4) and lo[1] == pytest.approx(1.8e4) and 1.73e4 < lo[1]
    for key in ("mass", "link_damping", "rotor_inertia", "motor_damping"):
        assert inside[key].all(), key


# --------------------------------------------------------------------------------------------- validation
SCARA = load("scara2")


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"stiffness": [1e4, -5.0], "rotor_inertia": 1.0},
     r"stiffness of joint 'joint2' is -5\.0; it must be finite and > 0"),
    ({"stiffness": 0.0, "rotor_inertia": 1.0}, r"stiffness of joint 'joint1' is 0\.0"),
    ({"stiffness": 1e4, "rotor_inertia": 0.0}, r"rotor_inertia of joint 'joint1' is 0\.0"),
    ({"stiffness": 1e4, "rotor_inertia": [1.0, -0.2]}, r"rotor_inertia of joint 'joint2' is -0\.2"),
    ({"stiffness": 1e4, "rotor_inertia": 1.0, "link_damping": [-0.1, 0.0]},
     r"link_damping of joint 'joint1' is -0\.1; it must be finite and >= 0"),
    ({"stiffness": 1e4, "rotor_inertia": 1.0, "motor_damping": [0.0, -1.0]}, r"motor_damping of joint 'joint2'"),
    ({"stiffness": [1.0, 2.0, 3.0], "rotor_inertia": 1.0}, r"stiffness has shape \(3,\), expected a scalar, \(2,\)"),
    ({"stiffness": 1e4, "rotor_inertia": np.ones((3, 3))}, r"rotor_inertia has shape \(3, 3\)"),
    ({"stiffness": [[1e4, 1.0], [0.0, 1e4]], "rotor_inertia": 1.0}, r"stiffness must be diagonal"),
    ({"stiffness": 1e4, "rotor_inertia": 1.0, "motor_damping": [[1.0, 0.0], [0.5, 1.0]]}, r"motor_damping must be"),
    ({"stiffness": np.nan, "rotor_inertia": 1.0}, r"stiffness of joint 'joint1' is nan; it must be finite"),
    ({"stiffness": 1e4, "rotor_inertia": [1.0, np.inf]}, r"rotor_inertia of joint 'joint2' is inf"),
    ({"stiffness": [[1e4, 0.0], [0.0, np.nan]], "rotor_inertia": 1.0}, r"stiffness of joint 'joint2' is nan"),
    ({"stiffness": 1e4, "motor_inertia": 1e-4}, r"motor_inertia together with gear_ratio"),
    ({"stiffness": 1e4}, r"give rotor_inertia \(link side\), or motor_inertia together with gear_ratio"),
    ({"stiffness": 1e4, "rotor_inertia": 1.0, "motor_inertia": 1e-4, "gear_ratio": 50.0}, r"not both"),
    ({"stiffness": 1e4, "motor_inertia": 1e-4, "gear_ratio": [50.0, 0.0]}, r"gear_ratio of joint 'joint2' is 0\.0"),
])
def test_constructor_validation(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        FlexibleJointArm(SCARA, **kwargs)


def test_gains_normalised_once():
    """Scalar, vector and diagonal matrix give the same (n,) arrays; motor_inertia is reflected by G_r²."""
    a = FlexibleJointArm(SCARA, stiffness=2e4, rotor_inertia=[0.3, 0.4], motor_damping=np.diag([1.0, 2.0]))
    b = FlexibleJointArm(SCARA, stiffness=np.diag([2e4, 2e4]), rotor_inertia=np.diag([0.3, 0.4]),
                         motor_damping=[1.0, 2.0])
    for attr in ("Ks", "Jm", "D", "Dm"):
        assert getattr(a, attr).shape == (2,) and getattr(a, attr).dtype == np.float64
        np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
    np.testing.assert_array_equal(a.D, SCARA.damping)  # default: the URDF's damping
    c = FlexibleJointArm(SCARA, stiffness=2e4, motor_inertia=[1e-4, 2e-4], gear_ratio=[100.0, 50.0])
    np.testing.assert_allclose(c.Jm, [1.0, 0.5])
    assert c.motor_inertia is None


def test_state_and_parameter_validation():
    fj = thesis.scara2()
    with pytest.raises(ConfigError, match=r"state x has shape \(7,\), expected \(8,\)"):
        fj.split(np.zeros(7))
    with pytest.raises(ConfigError, match=r"state x has shape \(2, 4\)"):
        fj.dynamics(np.zeros((2, 4)), np.zeros(2))
    for u in (np.zeros(3), 1.0, np.zeros((2, 1))):  # a scalar or (2, 1) would broadcast silently
        with pytest.raises(ConfigError, match=r"motor torque u has shape .*, expected \(2,\)"):
            fj.dynamics(np.zeros(8), u)
    with pytest.raises(ConfigError, match=r"q1 has shape \(3,\)"):
        fj.state(np.zeros(3))
    P = fj.parameterization()
    with pytest.raises(ConfigError, match=r"unknown parameter or group 'Ks3'"):
        P.index(["Ks1", "Ks3"])
    with pytest.raises(ConfigError, match=r"unknown parameter or group 'links'"):
        P.split(["links"])
    np.testing.assert_array_equal(P.index(["Ks2", "stiffness"]), [0, 1])
    with pytest.raises(ConfigError, match=r"cannot perturb 'mass'"):
        fj.perturbed({"mass": 0.1})
    with pytest.raises(ConfigError, match=r"cannot perturb 'gear_ratio'"):
        fj.perturbed(0.1, only=["gear_ratio"])
    with pytest.raises(ConfigError, match=r"relative error of stiffness must be finite and > -1"):
        fj.perturbed({"stiffness": -1.0})
    with pytest.raises(ConfigError, match=r"relative error of rotor_inertia must be finite and > -1"):
        fj.perturbed({"rotor_inertia": [0.1, -1.5]})
    with pytest.raises(ConfigError, match=r"relative error of link_inertia must be finite"):
        fj.perturbed(np.nan, only=["link_inertia"])
    with pytest.raises(ConfigError, match=r"expected \(4,\) = \[link; motor\]"):
        fj.mixed_regressor(np.zeros(3), np.zeros(4), np.zeros(4))
    with pytest.raises(ConfigError, match=r"frequency must be finite and > 0"):
        stiffness_for_frequency(SCARA, -1.0, 0.5)
    with pytest.raises(ConfigError, match=r"mass must be finite and > 0"):
        fj.with_payload("tip", 0.0)
    with pytest.raises(ConfigError, match=r"frame 'nowhere' does not exist"):
        fj.with_payload("nowhere", 1.0)
