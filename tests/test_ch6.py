"""Chapter 6: H2 / nonlinear H∞ design step, rigid-arm laws, robust H∞ for flexible joints, section 6.5.

What is pinned and why the tolerances:

* design step: closed-form numbers (T21 = Q1/√N, ...) to 1e-12 relative, residual of (6.3.18) < 1e-12
  (measured ~1e-16); the printed T0's residuals (500, 779, 499) to 1e-3 relative;
* L2 gain (Lemma 6.3.1) on the *rigid* SCARA / panda, integrated in continuous time by RK4 (step 0.2 ms, the
  law evaluated at each stage; not the sampled simulator, since the property is continuous-time):
  worst-case disturbance d1 = γ⁻²T2 e_l gives ∫‖z‖² = γ²∫‖d1‖² + 2V0 - 2VT, measured ratio 1 - 2e-7
  (tolerance 1e-4); otherwise ratio ≤ 1;
* section 6.5 table: deterministic runs, pinned to 3 % (they move only if the plant integrator, the
  reference or the law changes).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm.analysis import l2_gain_run, sampled_check, slowest_sample_time
from flexarm.control.hinf import (
    FlexibleHinf,
    RigidH2,
    RigidHinf,
    continuous_abscissa,
    kp_rule,
)
from flexarm.control.hinf_design import (
    PRINTED,
    THESIS_BETA,
    THESIS_CASES,
    HinfDesign,
    format_table,
    formula_vs_print,
    h2_design,
    hinf_design,
    thesis_design,
)
from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis
from flexarm.scenarios import ch6, get, names
from flexarm.signals import Measurement, MeasurementError
from flexarm.trajectories import cartesian_square, rest_to_rest


@pytest.fixture(scope="module")
def square():
    return cartesian_square(profile="smooth")


# ----------------------------------------------------------------------------- design step
@pytest.mark.parametrize("case", [1, 2, 3])
def test_formula_design_solves_riccati(case):
    gamma, r = THESIS_CASES[case]
    d = thesis_design(case)
    N = 1 / r - gamma**-2
    b1, b2 = THESIS_BETA
    assert d.T21 == pytest.approx(math.sqrt(b1 / N) * np.eye(2), rel=1e-12)
    assert d.T22 == pytest.approx(math.sqrt(b2 / N) * np.eye(2), rel=1e-12)
    assert d.S == pytest.approx(math.sqrt(b1 * b2) * np.eye(2), rel=1e-12)
    assert d.K == pytest.approx(math.sqrt(b1 / b2) * np.eye(2), rel=1e-12)
    assert d.residual() < 1e-12
    assert d.R1 == pytest.approx(np.eye(2) / math.sqrt(N), rel=1e-12)  # 'thesis' convention
    lit = thesis_design(case, convention="literal")
    assert lit.R1.T @ lit.R1 == pytest.approx(d.N, rel=1e-12)  # R1ᵀR1 = R⁻¹ - γ⁻²I
    assert d.R1.T @ d.R1 == pytest.approx(np.linalg.inv(d.N), rel=1e-12)
    assert lit.T21 == pytest.approx(d.T21, rel=1e-12)  # conventions differ only in the reported R1
    assert d.scalar_T22


def test_formula_vs_print_table():
    rows = {(r["case"], r["quantity"]): r for r in formula_vs_print()}
    assert len(rows) == 18
    # printed R1 follows the inverse convention in cases 1, 2; case 3 prints 0.01 where 0.02 follows
    assert rows[(1, "R1")]["formula"] == pytest.approx(0.1155, abs=1e-4)
    assert rows[(2, "R1")]["formula"] == pytest.approx(0.0408, abs=1e-4)
    assert rows[(3, "R1")]["formula"] == pytest.approx(0.02, rel=1e-12)
    assert rows[(3, "R1")]["printed"] == 0.01
    # the printed T0 = R1·β (β where √β belongs); case 2's T21 = 25.5 is not even that (20.4)
    for case in (1, 3):
        assert PRINTED[case]["T21"] == pytest.approx(rows[(case, "R1")]["formula"] * 500, rel=2e-3)
        assert PRINTED[case]["T22"] == pytest.approx(rows[(case, "R1")]["formula"] * 10, rel=2e-3)
    assert rows[(2, "R1")]["formula"] * 500 == pytest.approx(20.41, abs=0.01)
    assert rows[(2, "T22")]["printed"] == pytest.approx(rows[(2, "R1")]["formula"] * 10, rel=5e-3)
    # formula values
    assert [rows[(c, "T21")]["formula"] for c in (1, 2, 3)] == pytest.approx([2.5820, 0.91287, 0.44721], rel=1e-4)
    assert [rows[(c, "T22")]["formula"] for c in (1, 2, 3)] == pytest.approx([0.36515, 0.12910, 0.063246], rel=1e-4)
    # acceptance measure: formula exact, printed and "literal T21 = R1ᵀQ1 with R1ᵀR1 = N" far off
    for c in (1, 2, 3):
        assert rows[(c, "residual")]["formula"] < 1e-12
    assert [rows[(c, "residual")]["printed"] for c in (1, 2, 3)] == pytest.approx([500.0, 779.1, 498.9], rel=1e-3)
    assert min(rows[(c, "residual")]["literal"] for c in (1, 2, 3)) > 1e3
    # slope of the sliding variable: √(β1/β2) = 7.07 vs the printed β1/β2 = 50 (62.2 in case 2)
    assert [rows[(c, "K")]["printed"] for c in (1, 2, 3)] == pytest.approx([50.04, 62.2, 50.0], rel=1e-3)
    text = format_table(formula_vs_print())
    assert "β1 used where √β1" in text and "slip" in text


def test_h2_is_the_gamma_to_infinity_limit():
    h2 = h2_design(0.01, beta=THESIS_BETA, n=2)
    assert h2.is_h2 and h2.residual() < 1e-12
    big = hinf_design(1e6, 0.01, beta=THESIS_BETA, n=2)
    assert big.T21 == pytest.approx(h2.T21, rel=1e-9)
    assert h2.T21 == pytest.approx(math.sqrt(500 * 0.01) * np.eye(2), rel=1e-12)


def test_general_spd_weights_solve_riccati():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    R = A @ A.T + 0.5 * np.eye(3)
    gamma = 2.0 * math.sqrt(np.linalg.eigvalsh(R).max())
    Q = np.diag(rng.uniform(1.0, 100.0, 6))
    d = hinf_design(gamma, R, Q)
    assert d.residual() < 1e-12
    assert not d.scalar_T22  # allowed; the certificate is then approximate (documented)


@pytest.mark.parametrize(("kwargs", "argument"), [
    ({"gamma": 0.05, "R": 0.01, "beta": THESIS_BETA, "n": 2}, "gamma"),   # R⁻¹ - γ⁻² = 100 - 400 < 0
    ({"gamma": 0.5, "R": 0.25, "beta": THESIS_BETA, "n": 2}, "gamma"),    # = 0: not positive definite
    ({"gamma": -1.0, "R": 0.01, "beta": THESIS_BETA, "n": 2}, "gamma"),
    ({"gamma": "x", "R": 0.01, "beta": THESIS_BETA, "n": 2}, "gamma"),
    ({"gamma": 0.2, "R": -0.01, "beta": THESIS_BETA, "n": 2}, "R"),
    ({"gamma": 0.2, "R": [[0.01, 0.02], [0.0, 0.01]]}, "R"),              # not symmetric
    ({"gamma": 0.2, "R": np.eye(3) * 0.01, "Q": np.eye(4)}, "Q"),          # wrong size
    ({"gamma": 0.2, "R": 0.01, "Q": -np.eye(4)}, "Q"),
    ({"gamma": 0.2, "R": 0.01, "beta": (-1.0, 10.0), "n": 2}, "beta1"),
    ({"gamma": 0.2, "R": 0.01, "beta": 3.0, "n": 2}, "beta"),
    ({"gamma": 0.2, "R": 0.01, "n": 2}, "Q"),
    ({"gamma": 0.2, "R": 0.01, "beta": THESIS_BETA, "n": 2, "convention": "x"}, "convention"),
])
def test_bad_design_inputs_name_the_argument(kwargs, argument):
    with pytest.raises(ConfigError, match=argument):
        hinf_design(**kwargs)


def test_s_not_positive_definite_message():
    """A positive definite Q whose S = ½[(Q1ᵀQ2 + Q2ᵀQ1) - (Q12 + Q12ᵀ)] is indefinite (for scalar blocks
    S = √(q11 q22) - q12 > 0 always; with 2×2 blocks it can fail)."""
    Q = np.array([[1.771, -2.272, -2.821, -0.836], [-2.272, 4.045, 3.9, 1.57], [-2.821, 3.9, 5.985, 0.636],
                  [-0.836, 1.57, 0.636, 1.856]])
    assert np.linalg.eigvalsh(Q).min() > 0
    with pytest.raises(ConfigError, match=r"Q gives S = .*positive definite"):
        hinf_design(0.2, 0.01, Q)


def test_law_checks_its_inputs():
    model = thesis.scara2_nominal()
    with pytest.raises(ConfigError, match="design"):
        FlexibleHinf(model, "case1", kp=1.0)
    with pytest.raises(ConfigError, match="3 joints"):
        FlexibleHinf(model, hinf_design(0.2, 0.01, beta=THESIS_BETA, n=3), kp=1.0)
    with pytest.raises(ConfigError, match="kp"):
        FlexibleHinf(model, thesis_design(1), kp=-1.0)
    with pytest.raises(ConfigError, match="feedback"):
        FlexibleHinf(model, thesis_design(1), kp=1.0, feedback="links")
    with pytest.raises(ConfigError, match="robust"):
        FlexibleHinf(model, thesis_design(1), kp=1.0, robust="tanh")
    with pytest.raises(ConfigError, match="evaluate_at"):
        RigidHinf(model, thesis_design(1), evaluate_at="q1")
    with pytest.raises(ConfigError, match="gamma"):
        HinfDesign.from_matrices(0.0, 0.01, np.eye(4), 1.0, 1.0)


# ----------------------------------------------------------------------------- L2 gain on the rigid arm
def _rigid_scara(nominal: bool) -> RigidArm:
    fj = thesis.scara2_nominal() if nominal else thesis.scara2()
    return RigidArm(fj.arm.model, damping=fj.link_damping, name=fj.name)


def _worst(t, q, v, e, de, law):
    d = law.design
    return d.gamma**-2 * np.linalg.solve(d.T22, d.T2 @ np.r_[e, de])  # d1 = T22 d = γ⁻² T2 e_l


def _sine(t, q, v, e, de, law):
    return np.array([5 * np.sin(7 * t), 3 * np.cos(11 * t) + 2])


def test_l2_gain_worst_case_is_tight():
    """Exact model, M, C at the measured state: the HJ equation holds exactly, so the worst-case
    disturbance d1* = γ⁻²T2 e_l turns the dissipation inequality into an equality."""
    truth = _rigid_scara(False)
    law = RigidHinf(truth, thesis_design(1), evaluate_at="measured")
    out = l2_gain_run(truth, law, cartesian_square(profile="smooth"), duration=0.8, step=2e-4,
                      disturbance=_worst, e0=[0.02, -0.01], de0=[0.1, 0.0])
    assert out["ratio"] == pytest.approx(1.0, abs=1e-5)
    assert out["int_dev2"] < 1e-12 * out["int_d2"]


@pytest.mark.parametrize(("nominal", "evaluate_at"), [(False, "measured"), (True, "reference")])
def test_dissipation_identity_any_disturbance(nominal, evaluate_at):
    """∫‖z‖² + γ²∫‖d1 - d1*‖² = γ²∫‖d1‖² + 2V0 - 2VT for an arbitrary disturbance (here a torque, and
    for (6.3.12) on the nominal model also the model error): checks T0, S and P = T0ᵀdiag(S, M0)T0."""
    truth = _rigid_scara(False)
    law = RigidHinf(_rigid_scara(nominal), thesis_design(1), evaluate_at=evaluate_at)
    out = l2_gain_run(truth, law, cartesian_square(profile="smooth"), duration=0.4, step=2e-4,
                      disturbance=_sine, e0=[0.02, -0.01], de0=[0.1, 0.0])
    assert out["identity_ratio"] == pytest.approx(1.0, abs=1e-4)
    assert out["gamma"] ** 2 * out["int_d2"] > out["V0"]  # the disturbance term dominates
    assert out["ratio"] < 1.0


def test_l2_gain_bound_with_model_error_and_torque_disturbance():
    """(6.3.12) on the Table 6.1 nominal model (33 % light, damping 37 % low) plus an external torque:
    ∫‖z‖² ≤ γ²∫‖d1‖² + 2V0 - 2VT with d1 the lumped disturbance of (6.3.13)."""
    truth, nominal = _rigid_scara(False), _rigid_scara(True)
    law = RigidHinf(nominal, thesis_design(1))

    out = l2_gain_run(truth, law, cartesian_square(profile="smooth"), duration=0.8, step=2e-4,
                      disturbance=_sine, e0=[0.02, -0.01], de0=[0.1, 0.0])
    assert out["ratio"] <= 1.0
    assert out["ratio"] == pytest.approx(0.457, abs=0.01)
    assert out["int_z2"] == pytest.approx(0.2358, rel=0.01)
    assert out["gamma"] ** 2 * out["int_d2"] == pytest.approx(0.4810, rel=0.01)


def test_h2_value_function_identity():
    """H2 law (6.2.12)+(6.2.19), exact model, no disturbance: V̇ = -½‖z‖², i.e. ∫‖z‖² = 2V0 - 2VT."""
    truth = _rigid_scara(False)
    law = RigidH2(truth, h2_design(0.01, beta=THESIS_BETA, n=2))
    out = l2_gain_run(truth, law, cartesian_square(profile="smooth"), duration=0.4, step=2e-4,
                      e0=[0.02, -0.01], de0=[0.1, 0.0])
    assert out["int_d2"] < 1e-16
    assert out["ratio"] == pytest.approx(1.0, abs=1e-4)


def test_l2_gain_worst_case_on_panda(get_arm):
    """Any URDF: the same equality on the 7-DOF panda (rigid, with gravity)."""
    arm = get_arm("panda")
    q0 = np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8])
    ref = rest_to_rest(q0, q0 + 0.3, 0.4, order=9)
    law = RigidHinf(arm, hinf_design(1.0, 0.1, beta=THESIS_BETA, n=7), evaluate_at="measured")
    out = l2_gain_run(arm, law, ref, duration=0.4, step=1e-4, disturbance=_worst, e0=np.full(7, 0.01))
    assert out["ratio"] == pytest.approx(1.0, abs=1e-4)


# ----------------------------------------------------------------------------- flexible-joint pieces
def test_q2d_and_its_derivatives(square):
    law = ch6.controller(1, "link")
    h = 1e-5
    for t in (0.05, 0.33, 0.71):
        mt, tau = law.motor_reference(square(t))
        p, m = law.motor_reference(square(t + h))[0], law.motor_reference(square(t - h))[0]
        assert mt.dq == pytest.approx((p.q - m.q) / (2 * h), rel=1e-5, abs=1e-8)
        assert mt.ddq == pytest.approx((p.dq - m.dq) / (2 * h), rel=1e-4, abs=1e-6)
        model = thesis.scara2_nominal()
        r = square(t)
        assert mt.q == pytest.approx(r.q + model.arm.inverse_dynamics(r.q, r.dq, r.ddq, damping=model.D) / model.Ks,
                                     rel=1e-12)
        assert tau == pytest.approx(model.Ks * (mt.q - r.q), rel=1e-12)


def test_motor_only_law_never_reads_links(square):
    law = ch6.controller(2, "motor")
    assert law.measures == frozenset({"q2", "v2"})
    r = square(0.3)
    y = Measurement(0.3, {"q2": r.q, "v2": r.dq}, source="test")
    assert law(0.3, y, r).shape == (2,)
    with pytest.raises(MeasurementError):
        ch6.controller(2, "link")(0.3, y, r)


def test_robust_terms_component_wise():
    """t = Y(ρ̄ ⊙ sgn η), η = Yᵀ s_m: s_mᵀ t = Σ ρ̄_i |η_i| (what the Lyapunov proof needs); the boundary
    layer agrees with it outside |s_m| < φ and is linear inside."""
    model, d, b = thesis.scara2_nominal(), thesis_design(1), thesis.scara2_bounds()
    sign = FlexibleHinf(model, d, kp=1.0, bounds=b, robust="sign")
    layer = FlexibleHinf(model, d, kp=1.0, bounds=b, robust="boundary", boundary=0.05)
    ddq, dq, dk = np.array([3.0, -20.0]), np.array([-1.0, 2.0]), np.array([1e-3, -2e-3])
    s = np.array([0.2, -0.3])
    t = sign.robust_terms(s, ddq, dq, dk)
    eta = np.r_[ddq * s, dq * s, dk * s]
    rho = np.r_[b.delta["rotor_inertia"], b.delta["motor_damping"], b.delta["stiffness"]]
    assert s @ t == pytest.approx(np.sum(rho * np.abs(eta)), rel=1e-12)
    assert layer.robust_terms(s, ddq, dq, dk) == pytest.approx(t, rel=1e-12)
    small = np.array([0.01, -0.02])
    assert layer.robust_terms(small, ddq, dq, dk) == pytest.approx(sign.robust_terms(small, ddq, dq, dk)
                                                                    * np.abs(small) / 0.05, rel=1e-12)
    assert FlexibleHinf(model, d, kp=1.0, bounds=None).robust_terms(s, ddq, dq, dk) == pytest.approx(0.0)


# ----------------------------------------------------------------------------- K_p rule and sampling
KP_EXPECTED = {(1, "link"): 250.0, (1, "motor"): 25.0, (2, "link"): 2500.0, (2, "motor"): 250.0,
               (3, "link"): 10000.0, (3, "motor"): 1250.0}


@pytest.mark.parametrize("key", sorted(KP_EXPECTED))
def test_kp_rule(key, square):
    case, fb = key
    kp, margin = kp_rule(thesis.scara2_nominal(), thesis_design(case), square, feedback=fb,
                         bounds=thesis.scara2_bounds())
    assert kp == KP_EXPECTED[key]
    assert margin > 1.0
    # the truth is stable too (continuous linearised loop along the square)
    law = ch6.controller(case, fb)
    assert max(continuous_abscissa(thesis.scara2(), law, square(t)) for t in np.linspace(0, 1.6, 9)) < 0


@pytest.mark.parametrize("case", [1, 2, 3])
def test_link_law_needs_large_enough_kp(case, square):
    """With link information K_p = R⁻¹ leaves the continuous loop unstable (non-collocated W e_l)."""
    d = thesis_design(case)
    law = FlexibleHinf(thesis.scara2_nominal(), d, kp=d.Rinv[0, 0], feedback="link", bounds=thesis.scara2_bounds())
    assert max(continuous_abscissa(thesis.scara2(), law, square(t)) for t in (0.0, 0.5, 0.9)) > 5.0


@pytest.mark.parametrize("key", [(1, "link"), (1, "motor"), (2, "motor")])
def test_sampled_check_brackets_the_limit(key, square):
    case, fb = key
    limit = ch6.SAMPLED_LIMITS[key]
    plant = thesis.scara2()
    def make():
        return ch6.controller(case, fb, declare_limit=False)

    assert sampled_check(plant, make, square, ch6.SAMPLE_TIMES[case]) < 1.0
    assert sampled_check(plant, make, square, limit / 1.05) < 1.0
    assert sampled_check(plant, make, square, 1.05 * limit) >= 1.0


def test_scenarios_refuse_slower_sampling():
    sc = get("ch6.case3_link")
    with pytest.raises(ConfigError, match="max_sample_time"):
        sc.run(sample_time=2e-4, duration=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(ch6.SAMPLED_LIMITS))
def test_sampled_limits_reproduce(key, square):
    case, fb = key
    T = slowest_sample_time(thesis.scara2(), lambda: ch6.controller(case, fb, declare_limit=False), square,
                            start=ch6.SAMPLED_LIMITS[key] / 1.6)
    assert T == pytest.approx(ch6.SAMPLED_LIMITS[key], rel=0.06)


# ----------------------------------------------------------------------------- section 6.5
#: (max link error [deg] per joint, RMS [deg] per joint, max Cartesian error [mm]) per case and feedback,
#: boundary-layer robust terms, formula design, K_p by the rule, T = 1 / 0.25 / 0.05 ms.
TABLE = {
    (1, "link"): ((0.1592, 0.1301), (0.0929, 0.0702), 1.557),
    (1, "motor"): ((0.2599, 0.2233), (0.1538, 0.1290), 2.644),
    (2, "link"): ((0.0378, 0.0445), (0.0185, 0.0195), 0.349),
    (2, "motor"): ((0.0781, 0.0764), (0.0413, 0.0357), 0.721),
    (3, "link"): ((0.0181, 0.0335), (0.0077, 0.0138), 0.190),
    (3, "motor"): ((0.0316, 0.0527), (0.0141, 0.0219), 0.325),
}


@pytest.fixture(scope="module")
def case_rows():
    return {(r["case"], r["feedback"]): r for r in ch6.case_table()}


def test_scenarios_registered():
    ours = [n for n in names() if n.startswith("ch6.")]
    assert ours == [f"ch6.case{c}_{fb}" for c in (1, 2, 3) for fb in ("link", "motor_only")]


@pytest.mark.parametrize("key", sorted(TABLE))
def test_case_table(key, case_rows):
    row = case_rows[key]
    mx, rms, cart = TABLE[key]
    assert row["status"] == "ok"
    assert row["sample_time"] == ch6.SAMPLE_TIMES[key[0]]
    assert row["max_link_error_deg"] == pytest.approx(mx, rel=0.03)
    assert row["rms_link_error_deg"] == pytest.approx(rms, rel=0.03)
    assert 1e3 * row["max_cartesian_error_m"] == pytest.approx(cart, rel=0.03)
    assert max(row["max_abs_u"]) < 120.0  # same torque as the feedforward (≈ 111 / 45.6 N m)


def test_thesis_claims(case_rows):
    # (2) smaller γ, smaller errors: with either feedback, every joint, max and RMS, and Cartesian
    for fb in ("link", "motor"):
        for key in ("max_link_error_deg", "rms_link_error_deg"):
            e = np.array([case_rows[(c, fb)][key] for c in (1, 2, 3)])
            assert np.all(np.diff(e, axis=0) < 0)
        cart = [case_rows[(c, fb)]["max_cartesian_error_m"] for c in (1, 2, 3)]
        assert cart[0] > cart[1] > cart[2]
    # (3) motor-only "almost the same": holds only as "same order": 1.5-2.1 times the link errors
    for c in (1, 2, 3):
        ratio = np.array(case_rows[(c, "motor")]["max_link_error_deg"]) / case_rows[(c, "link")]["max_link_error_deg"]
        assert np.all((ratio > 1.4) & (ratio < 2.3))


# ----------------------------------------------------------------------------- default constructions (#16)
def _drives_and_move(arm):
    """The arm with catalogue drives and the rest-to-rest move of the any-URDF acceptance (neutral pose
    pulled inside the limits, ±0.3 rad alternating, nonic, 1 s)."""
    import warnings

    from flexarm.flexjoint import with_drives

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDF damping dropped, with its notice
        plant = with_drives(arm)
    lo, hi = arm.position_limits
    lo, hi = np.where(np.isfinite(lo), lo, -math.pi), np.where(np.isfinite(hi), hi, math.pi)
    q0 = np.where(hi - lo > 0.7, np.clip(arm.neutral(), lo + 0.35, hi - 0.35), 0.5 * (lo + hi))
    q1 = np.clip(q0 + 0.3 * np.where(np.arange(arm.n) % 2 == 0, 1.0, -1.0), lo + 0.05, hi - 0.05)
    return plant, rest_to_rest(q0, q1, 1.0, order=9)


def _inertia_range(plant, ref):
    from flexarm.control.defaults import reference_configurations

    qs = reference_configurations(ref)
    Ms = [plant.arm.M(q) for q in qs]
    diag = np.array([np.diag(m) for m in Ms])
    kappa = np.max([np.abs(np.diag(plant.arm.gravity_derivative(q))) for q in qs], axis=0)
    return diag.min(axis=0), diag.max(axis=0), 1.0 / np.max([np.diag(np.linalg.inv(m)) for m in Ms], axis=0), kappa


def test_rigid_default_places_its_poles_inside_the_sampled_bound_of_a_light_wrist(get_arm):
    """UR10 with catalogue drives at 2 ms (wrist_3: link 0.5 g m² on a 30 g m² rotor, its spring mode at
    5.6 krad/s above Nyquist). The print's tied weights (K = ω, R⁻¹ = J ω) at joint_design's link-feedback
    limit give the wrist a velocity gain far below the drive's damping Dm: the damping compensation at the
    link velocity then feeds the aliased spring mode and the joint alone is unstable. The default's poles,
    placed per joint on the sampled one-joint model: every joint alone inside the check's margin, for
    every inertia it shows along the reference and either sign of the gravity stiffness; k_v = J K + R⁻¹
    inside the Routh bound J Dm/Jm; the slow pole K alone decays inside the margin; a retune scales K and
    R⁻¹ together (K/p kept, so the slow pole stays the same fraction of the bandwidth)."""
    from flexarm.analysis.pre_run import default_margin
    from flexarm.control.defaults import joint_design
    from flexarm.control.hinf import rigid_link_gains, rigid_link_radius, rigid_weights

    T = 0.002
    plant, ref = _drives_and_move(get_arm("ur10"))
    limit = 1.0 - default_margin(ref, T)
    Jm, Ks, Dm = plant.rotor_inertia, plant.stiffness, plant.motor_damping
    M_min, M_max, M_app, kappa = _inertia_range(plant, ref)
    d = joint_design(plant, sample_time=T, reference=ref, flexible_aware=False, link_feedback=True)

    def worst(i, K, rinv):
        return max(rigid_link_radius(M, Jm[i], Ks[i], Dm[i], k, K, rinv, T)
                   for M in (M_min[i], M_max[i], M_app[i]) for k in (kappa[i], -kappa[i]))

    R, Q = rigid_weights(d)  # the print's tied weights: K = √(β1/β2) = ω, R⁻¹ = J ω
    wrist = plant.arm.joint_names.index("wrist_3_joint")
    tied_K, tied_rinv = np.sqrt(Q[:plant.n] / Q[plant.n:]), 1.0 / R
    assert worst(wrist, tied_K[wrist], tied_rinv[wrist]) > 1.0

    K, rinv = rigid_link_gains(plant, d, ref)
    for i in range(plant.n):
        assert worst(i, K[i], rinv[i]) < limit, plant.arm.joint_names[i]
        for M in (M_min[i], M_max[i], M_app[i]):
            assert (M + Jm[i]) * K[i] + rinv[i] < Dm[i] * (M + Jm[i]) / Jm[i]
        assert math.exp(-K[i] * T) < limit and K[i] <= rinv[i] / d.inertia[i] * (1 + 1e-12)

    law = RigidH2.default(plant, sample_time=T, reference=ref)
    assert law.link.K.diagonal() == pytest.approx(K, rel=1e-9)
    assert law.design.Rinv.diagonal() == pytest.approx(rinv, rel=1e-9)
    slow = RigidHinf.default(plant, sample_time=T, reference=ref, bandwidth=0.6 * law.default_design.bandwidth)
    assert slow.link.K.diagonal() == pytest.approx(0.6 * K, rel=1e-9)
    assert slow.design.Rinv.diagonal() == pytest.approx(0.6 * rinv, rel=1e-9)


def test_flexible_default_compensates_the_gravity_stiffness_its_motor_loop_cannot_hold():
    """Kinova Gen3 + 2F-85 with catalogue drives at 2 ms, gen3_joint_2: link 2.7 kg m² on a 0.019 kg m² rotor,
    gravity stiffness κ = 36 N m/rad. (6.4.13)'s motor PD is (over)damped, P K ≤ K_v²/(4 (Jm + M)), and
    sampled K_v T/Jm < 2: its stiffness stays below κ, so with G0 at q1d only (as printed) no motor gain keeps
    the joint alone stable. With G0(q1d + e_m) - G0(q1d) (``gravity="estimate"``, the default) the joint
    alone is inside the check's margin; the term is exactly that difference of the model's gravity."""
    import warnings

    import flexarm as fa
    from flexarm.analysis.pre_run import default_margin
    from flexarm.control.defaults import joint_design
    from flexarm.control.hinf import joint_loop_radius, motor_only_gains

    T = 0.002
    path = __import__("pathlib").Path(__file__).parent / "robots" / "kinova_gen3_2f85" / "gen3_2f85.urdf"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # meshes not vendored, gripper mimic joints locked
        arm = fa.load(str(path), check_meshes=False)
    plant, ref = _drives_and_move(arm)
    limit = 1.0 - default_margin(ref, T)
    i = arm.joint_names.index("gen3_joint_2")
    _, M_max, _, kappa = _inertia_range(plant, ref)
    M, Jm, Ks, Dm = M_max[i], plant.rotor_inertia[i], plant.stiffness[i], plant.motor_damping[i]
    assert (2 * Jm / T) ** 2 / (4 * (M + Jm)) < kappa[i]  # the largest stiffness b < 2 allows is below κ

    d = joint_design(plant, sample_time=T, reference=ref, flexible_aware=True)
    K, P = motor_only_gains(plant, d, ref, gravity="reference")
    assert joint_loop_radius(M, Jm, Ks, Dm, kappa[i], K[i], P[i], T) > 1.0  # the best gain of the search
    K, P = motor_only_gains(plant, d, ref, gravity="estimate")
    assert max(joint_loop_radius(M, Jm, Ks, Dm, k, K[i], P[i], T, gravity_compensated=True)
               for k in (kappa[i], -kappa[i])) < limit

    law = FlexibleHinf.default(plant, sample_time=T, reference=ref)
    assert law.gravity == "estimate" and law.kp[i] == pytest.approx(P[i] - M * K[i], rel=1e-9)
    printed = FlexibleHinf(plant, law.design, kp=law.kp, feedback="motor")
    r = ref(0.4)
    q2d = law.motor_reference(r)[0]
    e_m = np.linspace(-0.01, 0.01, arm.n)
    y = Measurement(0.4, {"q2": q2d.q + e_m, "v2": q2d.dq}, source="test")
    assert law(0.4, y, r) - printed(0.4, y, r) == pytest.approx(arm.G(r.q + e_m) - arm.G(r.q), rel=1e-12, abs=1e-12)
    with pytest.raises(ConfigError, match="gravity"):
        FlexibleHinf(plant, law.design, kp=law.kp, gravity="link")
