"""Chapter 4: the robust law (flexarm.control.robust, scenarios ch4.*).

* Theorem 4.3.2 checked numerically (T = 0.1 ms, analytic q̇2d/q̈2d with the plant's link jet, truth
  inside the bounds): V(k+1) - V(k) <= T × Σ ρ_i|ξ_i|δ/(|ξ_i|+δ), the robust terms' allowance, on one_link,
  scara2 and the flexible panda with gravity.
* The implicit row 1 of (4.3.3) (K̂s = K̄s + U_k1 depends on q2d) is solved exactly.
* Section 4.5 cases 1-3 both directions, without/with robust terms; γ study (printed γ1 = 0.01 chatters).
* Bad input -> ConfigError.
"""

from __future__ import annotations

import numpy as np
import pytest

from _cases import link_motor_case
from flexarm.control.robust import RobustController, implicit_motor_offset, relative_bounds
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis
from flexarm.scenarios import ch4
from flexarm.sim import simulate

T_CONT = 1e-4
ALL = ("stiffness", "link_inertia", "link_damping", "rotor_inertia", "motor_damping")


def _arm(name):
    return link_motor_case(name, one_link_offset=(0.01, 0.015))


@pytest.mark.parametrize("name", ["one_link", "scara2", "panda"])
def test_lyapunov_decrease_up_to_the_robust_allowance(name):
    plant, ref, x0, duration, gains = _arm(name)
    r = 0.3
    model = plant.perturbed(dict.fromkeys(ALL, 1 / (1 + r) - 1))      # truth on the bound
    law = RobustController(model, sample_time=T_CONT, relative_bounds={"stiffness": r, "link": r, "motor": r},
                           gamma1=10.0, gamma2=0.1, derivatives="analytic", jet_model=plant, truth=plant, **gains)
    res = simulate(plant, law, ref, sample_time=T_CONT, duration=duration, x0=x0)
    V, allow = res.internals["V"], res.internals["V_allowance"]
    assert np.all(allow <= res.internals["V_allowance_max"] + 1e-15)
    assert np.max(np.diff(V) - T_CONT * allow[:-1]) <= 1e-9 * V[0]
    assert V[-1] < 0.1 * V[0]


def test_implicit_row_1_is_solved_exactly():
    rng = np.random.default_rng(0)
    K, rho = 8000.0, 4000.0
    for delta in (1e-8, 1e-2, 1.0, 1e3):
        tau = 50 * rng.standard_normal(500)
        a = rng.standard_normal(500) * np.exp(3 * rng.standard_normal(500))
        w, ks = implicit_motor_offset(tau, a, K, rho, delta)
        z = a * w
        np.testing.assert_allclose(K * w - rho * a * w**2 / (np.abs(z) + delta), tau, atol=1e-10)
        np.testing.assert_allclose(ks * w, tau, atol=1e-10)                    # K̂s (q2d - q1d) = τ
        np.testing.assert_allclose(ks, K + rho * (-z) / (np.abs(z) + delta))   # K̂s = K̄s + U_k1(q2d)
        assert np.all((ks > K - rho) & (ks < K + rho))
    # switching limit δ -> 0: |w| = |τ| / (K̄s - ρ sgn(aτ))
    w, _ = implicit_motor_offset(np.array([2.0, 2.0]), np.array([1.0, -1.0]), 10.0, 4.0, 1e-12)
    np.testing.assert_allclose(w, [2.0 / 6.0, 2.0 / 14.0], rtol=1e-9)
    np.testing.assert_array_equal(implicit_motor_offset(np.zeros(1), np.ones(1), 10.0, 4.0, 0.1)[0], [0.0])


# ----------------------------------------------------------------------------- section 4.5
CASES = [(1, "light"), (1, "heavy"), (2, "light"), (2, "heavy"), (3, None)]
#: (max link error [deg], RMS link error [deg], max |u| [N m], RMS Δu [N m]), plain / robust at the
#: default γ1 = 10, γ2 = 0.1 / robust at the printed γ1 = 0.01.
TABLE = {
    (1, "light"): [(0.4769, 0.2329, 83.1, 1.676), (0.3488, 0.1911, 84.4, 1.714), (0.1778, 0.0732, 687.6, 114.4)],
    (1, "heavy"): [(0.6710, 0.3621, 96.8, 2.178), (0.4713, 0.2955, 91.1, 2.213), (0.2858, 0.1206, 1108.3, 242.3)],
    (2, "light"): [(0.6555, 0.3273, 81.1, 1.610), (0.4466, 0.2607, 83.1, 1.705), (0.3173, 0.1249, 1267.3, 281.3)],
    (2, "heavy"): [(1.5678, 0.8325, 109.3, 2.667), (1.0198, 0.6215, 120.6, 5.005), (0.7587, 0.2914, 5364.8, 955.9)],
    (3, None): [(0.7978, 0.2525, 115.3, 2.090), (0.5372, 0.1672, 118.7, 2.185), (0.2564, 0.0775, 1127.5, 219.1)],
}


def _figures(res):
    m = res.metrics()
    return (m["max_link_error_deg"][0], m["rms_link_error_deg"][0], m["max_abs_u"][0], m["rms_du"][0])


@pytest.mark.parametrize("number, direction", CASES)
def test_section_4_5_case(number, direction):
    plain = _figures(ch4.case(number, direction, robust=False).run())
    robust = _figures(ch4.case(number, direction).run())
    printed = _figures(ch4.case(number, direction, gamma1=ch4.THESIS_GAMMA1, gamma2=ch4.THESIS_GAMMA2).run())
    for got, want in zip((plain, robust, printed), TABLE[(number, direction)], strict=True):
        np.testing.assert_allclose(got, want, rtol=0.05)
    # default γ: the robust terms reduce max and RMS error, without chatter
    assert robust[0] < plain[0] and robust[1] < plain[1]
    assert robust[2] <= 1.25 * plain[2] and robust[3] <= 2.0 * plain[3] + 0.5
    # printed γ1 = 0.01: even smaller error, but torque chatter (Δu tens to hundreds of times larger)
    assert printed[1] < robust[1] and printed[3] > 40 * plain[3] and printed[2] > 5 * plain[2]


def test_case_3_load_exceeds_the_bounds():
    """2 kg at 0.5 m adds 0.5 kg m² to J1 = 0.618 (+81 %), beyond the 50 % bound of the experiments."""
    sc = ch4.case(3)
    loaded = sc.plant.link_arm(1.0)
    added = loaded.M([0.0])[0, 0] - sc.plant.arm.M([0.0])[0, 0]
    assert added == pytest.approx(2.0 * 0.5**2)
    assert added / 0.618 > 0.5


@pytest.mark.slow
def test_gamma_study():
    """γ1 sweep (γ2 = 0.1): 10 is the smallest γ1 at which every case is chatter-free."""
    clean = {}
    for g1 in (0.01, 0.1, 1.0, 3.0, 5.0, 10.0, 100.0):
        ok = True
        for number, direction in CASES:
            plain = _figures(ch4.case(number, direction, robust=False).run())
            rob = _figures(ch4.case(number, direction, gamma1=g1).run())
            ok &= rob[2] <= 1.25 * plain[2] and rob[3] <= 2.0 * plain[3] + 0.5 and rob[1] < plain[1]
        clean[g1] = ok
    assert [g for g, ok in clean.items() if ok] == [10.0, 100.0]


# ----------------------------------------------------------------------------- bad input
def _param():
    return thesis.one_link().parameterization()


@pytest.mark.parametrize("kwargs, match", [
    ({"bounds": [1.0, 0.1]}, r"bounds has shape \(2,\), expected \(5,\)"),
    ({"bounds": [100.0, 0.1, 0.1, -0.1, 0.0]}, "bounds of parameter 'Jm1'"),
    ({"bounds": [9000.0, 0.1, 0.1, 0.0, 0.0]}, "stiffness bounds must be smaller"),
    ({"bounds": {"ZZ7": 0.1}}, "unknown parameter or group 'ZZ7'"),
    ({"relative_bounds": {"links": 0.5}}, "unknown parameter or group 'links'"),
    ({"relative_bounds": {"link": -0.5}}, "relative bound"),
    ({"bounds": np.zeros(5), "relative_bounds": {"link": 0.5}}, "either bounds"),
    ({"gamma1": 0.0}, "gamma1"),
    ({"gamma2": -1.0}, "gamma2"),
    ({"kd2": [1.0, 2.0]}, "kd2 has shape"),
    ({"lam": -10.0}, "lam"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        RobustController(thesis.one_link(), sample_time=0.002, **kwargs)


def test_relative_bounds_helper():
    p = _param()
    rho = relative_bounds(p, {"link": 0.5, "Ks1": 0.3})
    np.testing.assert_allclose(rho, [0.3 * 8208.7, 0.5 * 0.618, 0.5 * 0.22, 0.0, 0.0])
