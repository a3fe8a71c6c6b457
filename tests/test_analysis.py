"""Sampled-data stability (flexarm.analysis.sampled_stability) predicts what the simulator does.

Motor PD at 2 ms: the motor velocity loop Jm q̈2 = -Kv q̇2 sampled with a zero-order hold has the pole
z ≈ 1 - T Kv / Jm, which leaves the unit disc once Kv > ~2 Jm / T. On the one-link arm of Table 2.1
(Jm = 0.45, T = 2 ms) that is ~450 N m s/rad (exactly 447.26 with the spring and Dm, from the matrix
exponential below); the same law is stable in continuous time for any Kv > 0.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from flexarm.analysis import sampled_stability
from flexarm.control import MotorPD, PDGravity
from flexarm.errors import ConfigError, DivergenceError
from flexarm.flexjoint import thesis
from flexarm.sim import simulate
from flexarm.trajectories import JointMove, rest_to_rest

T = 0.002
KP = 2000.0


@pytest.fixture(scope="module")
def one_link():
    return thesis.one_link()


@pytest.fixture(scope="module")
def move():
    """0.5 rad septic move in 1 s, then 1 s at rest."""
    return JointMove([[0.0], [0.5]], [1.0], dwell=[0.0, 1.0], order=7)


def exact_zoh_radius(kv: float, sample_time: float = T) -> tuple[float, np.ndarray]:
    """Spectral radius of the exact ZOH map of the linear one-link loop (no gravity on this arm),
    built by hand from Table 2.1 and Ja = 0.618: x = (q1, v1, q2, v2), u = -Kp q2 - Kv v2 + const."""
    t = thesis.TABLE_2_1
    Ja, Ks, Jm, Da, Dm = 0.618, t["Ks"], t["Jm"], t["Da"], t["Dm"]
    A = np.array([[0, 1, 0, 0], [-Ks / Ja, -Da / Ja, Ks / Ja, 0], [0, 0, 0, 1], [Ks / Jm, 0, -Ks / Jm, -Dm / Jm]])
    B = np.array([0, 0, 0, 1 / Jm])
    E = scipy.linalg.expm(np.block([[A, B[:, None]], [np.zeros((1, 5))]]) * sample_time)
    lam = np.linalg.eigvals(E[:4, :4] - np.outer(E[:4, 4], [0, 0, KP, kv]))
    return float(np.abs(lam).max()), lam


# ---------------------------------------------------------------------------- one link, PD + gravity
@pytest.mark.parametrize("kv, radius", [(300, 0.98670), (440, 0.99097), (460, 1.05630), (600, 1.67330)])
def test_radius_agrees_with_the_exact_zoh_map(one_link, move, kv, radius):
    st = sampled_stability(one_link, PDGravity(one_link, kp=KP, kv=kv), move, sample_time=T, t=0.5 if kv < 600 else T)
    exact, lam = exact_zoh_radius(kv)
    assert st.spectral_radius == pytest.approx(radius, abs=2e-5)
    # the simulator's RK4 map (one substep, h|λ| = 0.35) vs the matrix exponential
    assert st.spectral_radius == pytest.approx(exact, abs=3e-4)
    assert st.stable == (kv < 450) and st.sample_time == T and st.dimension == 10 and st.substeps == 1
    # the critical mode is the motor-velocity one, z ≈ 1 - T Kv / Jm: real and negative (it oscillates at
    # the Nyquist frequency), the dominant one once unstable
    nyquist = st.eigenvalues[np.argmin(st.eigenvalues.real)]
    assert abs(nyquist.imag) < 1e-9 and nyquist.real == pytest.approx(lam.real.min(), abs=3e-4)
    assert nyquist.real < -0.3 and (abs(nyquist) == st.spectral_radius) == (kv > 450)
    assert ("UNSTABLE" in str(st)) == (kv > 450)


def test_critical_gain_is_about_2_jm_over_t(one_link, move):
    """The exact ZOH boundary is Kv* = 447.26 N m s/rad (2 Jm / T = 450); sampled_stability puts Kv* ± 1
    on the right sides of it."""
    kv_star = scipy.optimize.brentq(lambda kv: exact_zoh_radius(kv)[0] - 1.0, 400, 500, xtol=1e-9)
    assert kv_star == pytest.approx(447.26, abs=0.01)
    assert kv_star == pytest.approx(2 * thesis.TABLE_2_1["Jm"] / T, rel=0.01)
    below = sampled_stability(one_link, PDGravity(one_link, kp=KP, kv=kv_star - 1), move, sample_time=T, t=T)
    above = sampled_stability(one_link, PDGravity(one_link, kp=KP, kv=kv_star + 1), move, sample_time=T, t=T)
    assert below.stable and not above.stable


@pytest.mark.parametrize("kv", [300, 440])
def test_predicted_stable_runs_track(one_link, move, kv):
    res = simulate(one_link, PDGravity(one_link, kp=KP, kv=kv), move, sample_time=T)
    m = res.metrics()
    assert m["status"] == "ok"
    assert max(m["max_link_error_deg"]) < 0.25
    assert max(res.metrics(1.5, 2.0)["max_link_error_deg"]) < 0.002  # settled at rest
    assert max(res.metrics(1.5, 2.0)["max_abs_u"]) < 1e-3


def test_predicted_unstable_460_diverges_at_the_predicted_rate(one_link, move):
    """Kv = 460: radius 1.0563 per sample. The run diverges (just after 1 s); before that the torque
    envelope grows by the predicted factor per sample."""
    with pytest.raises(DivergenceError, match=r"joint 'joint1'") as info:
        simulate(one_link, PDGravity(one_link, kp=KP, kv=460), move, sample_time=T)
    res = info.value.result
    assert 0.9 < info.value.time < 1.3
    a = np.abs(res.u[res.window(0.5, 0.75)]).max()
    b = np.abs(res.u[res.window(0.75, 1.0)]).max()
    rate = (b / a) ** (1 / 125)  # 125 samples between the windows
    assert rate == pytest.approx(1.0563, rel=2e-3)
    stable = simulate(one_link, PDGravity(one_link, kp=KP, kv=440), move, sample_time=T)
    assert max(res.metrics(0.75, 1.0)["max_link_error_deg"]) > 10 * max(stable.metrics(0.75, 1.0)["max_link_error_deg"])


def test_predicted_unstable_600_diverges_fast(one_link, move):
    with pytest.raises(DivergenceError) as info:
        simulate(one_link, PDGravity(one_link, kp=KP, kv=600), move, sample_time=T)
    assert info.value.time < 0.2
    with pytest.raises(DivergenceError, match=r"before the linearisation point"):
        sampled_stability(one_link, PDGravity(one_link, kp=KP, kv=600), move, sample_time=T, t=0.5)


def test_the_same_law_is_stable_in_continuous_time(one_link, move):
    """Kv = 600 is fine once the loop is fast (T = 0.05 ms): continuous-time poles in the left half plane,
    sampled radius < 1, and the run tracks."""
    t = thesis.TABLE_2_1
    Ja, Ks, Jm, Da, Dm = 0.618, t["Ks"], t["Jm"], t["Da"], t["Dm"]
    A = np.array([[0, 1, 0, 0], [-Ks / Ja, -Da / Ja, Ks / Ja, 0], [0, 0, 0, 1],
                  [Ks / Jm, 0, -(Ks + KP) / Jm, -(Dm + 600) / Jm]])
    assert np.linalg.eigvals(A).real.max() < -3.0
    fast = 0.00005
    st = sampled_stability(one_link, PDGravity(one_link, kp=KP, kv=600), move, sample_time=fast, t=fast)
    assert st.stable and st.spectral_radius == pytest.approx(exact_zoh_radius(600, fast)[0], abs=1e-7)
    res = simulate(one_link, PDGravity(one_link, kp=KP, kv=600), move, sample_time=fast, duration=0.3)
    assert res.status == "ok" and max(res.metrics()["max_link_error_deg"]) < 0.2


# ---------------------------------------------------------------------------- SCARA, MotorPD of 5.7
@pytest.mark.parametrize("t, radius", [(0.002, 0.9554), (0.4, 0.9540), (0.8, 0.9677)])
def test_thesis_motor_pd_is_sampled_stable_at_2ms(scara, square, t, radius):
    """Kp = 100, Kv = 2 read at link level (u = G Kp (q1d - q2) + G Kv (dq1d - dq2)): link gains G Kv =
    200 / 100 N m s/rad, T G Kv / Jm = 0.22 / 0.45: stable along the square (and the run is: test_sim)."""
    law = MotorPD(scara)
    np.testing.assert_allclose(law.kv_link, 2 * scara.gear_ratio)
    st = sampled_stability(scara, law, square, sample_time=T, t=t)
    assert st.stable and st.spectral_radius == pytest.approx(radius, abs=2e-4)
    assert st.dimension == 20  # 8 plant states + prev v2 (2) + the delivered measurement (5 x 2)


def test_motor_shaft_reading_of_the_thesis_pd_is_unstable_at_2ms(scara, square):
    """The other reading (u as motor-shaft torque, link gains G² Kp, G² Kv): T G² Kv / Jm ≈ 22 on both
    joints, so the motor pole is near 1 - 22 = -21: predicted radius 21.9 and the run blows up within
    a few samples; at T = 0.05 ms (T G² Kv / Jm = 0.56) the same law is stable and tracks."""
    G = scara.gear_ratio
    ratio = T * G**2 * 2 / scara.rotor_inertia
    np.testing.assert_allclose(ratio, [22.28, 22.38], atol=0.01)
    law = MotorPD(scara, kp=100 * G, kv=2 * G)
    np.testing.assert_allclose(law.kv_link, 2 * G**2)
    st = sampled_stability(scara, law, square, sample_time=T, t=T)
    assert not st.stable
    assert st.spectral_radius == pytest.approx(21.92, abs=0.01)
    assert st.spectral_radius == pytest.approx(ratio.max() - 1, rel=0.05)
    with pytest.raises(DivergenceError) as info:
        simulate(scara, MotorPD(scara, kp=100 * G, kv=2 * G), square, sample_time=T)
    assert info.value.time < 0.05
    fast = 0.00005
    st = sampled_stability(scara, MotorPD(scara, kp=100 * G, kv=2 * G), square, sample_time=fast, t=fast)
    assert st.stable
    res = simulate(scara, MotorPD(scara, kp=100 * G, kv=2 * G), square, sample_time=fast, duration=0.1)
    assert res.status == "ok" and max(res.metrics()["max_link_error_deg"]) < 0.1


def test_sampled_stability_rejects_a_point_beyond_the_reference(one_link):
    with pytest.raises(ConfigError, match=r"lies beyond the reference"):
        sampled_stability(one_link, PDGravity(one_link, kp=KP, kv=300), rest_to_rest(0.0, 0.5, 1.0),
                          sample_time=T, t=1.5)
