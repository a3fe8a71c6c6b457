"""The sampled-data closed-loop simulator: integration accuracy, measurement enforcement, the PD baseline
on the thesis square, bad input, divergence, torque saturation, and the Result (files, metrics, plots)."""

from __future__ import annotations

import contextlib
import json
import signal

import numpy as np
import pytest
import scipy.linalg

from _cases import ZeroTorque
from flexarm.control import Law, MotorPD, PDGravity
from flexarm.errors import ConfigError, DivergenceError
from flexarm.flexjoint import thesis
from flexarm.scenarios import get as get_scenario
from flexarm.scenarios.baselines import flexible_panda
from flexarm.signals import Estimate, MeasurementError
from flexarm.sim import ClosedLoop, Result, Sensors, TorqueDisturbance, simulate
from flexarm.sim.loop import RK4_STEP_FACTOR
from flexarm.trajectories import rest_to_rest

T_THESIS = 0.002


@contextlib.contextmanager
def time_limit(seconds: int):
    """Fail instead of hanging (the adaptive integrator used to loop forever on a NaN derivative)."""
    if not hasattr(signal, "SIGALRM"):  # pragma: no cover - non-Unix
        yield
        return

    def boom(signum, frame):
        raise TimeoutError(f"took longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def panda():
    plant, q0 = flexible_panda()
    ref = rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 1.5, order=7)
    return plant, q0, ref


@pytest.fixture(scope="module")
def square_pd_result():
    return get_scenario("ch5.square_pd").run()


# ============================================================================ integration accuracy
def test_fastest_mode_is_the_hand_built_two_mass_eigenvalue():
    """One link (Table 2.1): the linearised plant is the two-mass oscillator built here by hand from
    Ja = 0.618 (URDF), Ks, Jm, Da, Dm; its largest |λ| (177.45 1/s, undamped ω = √(Ks(1/Ja + 1/Jm)) =
    177.55 rad/s) is what the Result reports, and the step obeys h·|λ| <= 0.5 with the fewest substeps."""
    p = thesis.one_link()
    t = thesis.TABLE_2_1
    Ja = 0.618
    assert p.arm.M(np.zeros(1))[0, 0] == pytest.approx(Ja, rel=1e-9)
    Ks, Jm, Da, Dm = t["Ks"], t["Jm"], t["Da"], t["Dm"]
    A = np.array([[0, 1, 0, 0],                         # x = (q1, v1, q2, v2)
                  [-Ks / Ja, -Da / Ja, Ks / Ja, 0],
                  [0, 0, 0, 1],
                  [Ks / Jm, 0, -Ks / Jm, -Dm / Jm]])
    lam_max = np.abs(np.linalg.eigvals(A)).max()
    assert lam_max == pytest.approx(177.4495, abs=1e-3)
    assert np.sqrt(Ks * (1 / Ja + 1 / Jm)) == pytest.approx(177.55, abs=0.01)
    for T in (0.002, 0.02):
        res = simulate(p, ZeroTorque(1), rest_to_rest(0.0, 0.0, 1.0), duration=0.1, sample_time=T)
        assert res.meta["fastest_mode"] == pytest.approx(lam_max, rel=1e-9)
        m = res.meta["substeps"]
        assert (T / m) * lam_max <= RK4_STEP_FACTOR < (T / (m - 1) if m > 1 else np.inf) * lam_max
    assert simulate(p, ZeroTorque(1), rest_to_rest(0.0, 0.0, 1.0), duration=0.1, sample_time=0.02).meta[
        "substeps"] == 8


def test_auto_step_is_stable_and_passive_where_one_step_per_sample_blows_up():
    """Free one-link arm released with a 0.01 rad spring deflection, T = 20 ms (T·|λ| = 3.5): one RK4
    step per sample is beyond RK4's stability limit (~2.8) and diverges; the auto-sized 8 substeps give
    a non-increasing energy (u = 0: dE/dt = -dissipation, P3) that follows the reference integrator's."""
    p = thesis.one_link()
    ref = rest_to_rest(0.0, 0.0, 1.0)
    x0 = p.state(np.zeros(1), None, np.array([0.01]))
    with pytest.raises(DivergenceError):
        simulate(p, ZeroTorque(1), ref, sample_time=0.02, substeps=1, x0=x0)
    res = simulate(p, ZeroTorque(1), ref, sample_time=0.02, x0=x0)
    good = simulate(p, ZeroTorque(1), ref, sample_time=0.02, x0=x0, method="reference")
    E, E_ref = p.energy_along(res.x), p.energy_along(good.x)
    assert E[0] == pytest.approx(0.5 * thesis.TABLE_2_1["Ks"] * 0.01**2, rel=1e-12)
    assert np.all(np.diff(E) <= 1e-12)
    assert E[-1] < 1e-3 * E[0]  # damped out in 1 s
    # h·|λ| = 0.44: RK4 damps the 28 Hz joint mode numerically by ~(h ω)^6/144 per step, so over the 28
    # periods the energy drifts below the exact one, by at most 3 % of it
    assert np.all(E <= E_ref + 1e-12)
    np.testing.assert_allclose(E, E_ref, rtol=0.04, atol=1e-6 * E[0])


@pytest.mark.parametrize("case", ["scara2", "panda"])
def test_rk4_matches_the_adaptive_reference(case, scara, square, panda):
    """RK4 with the auto-sized step vs DOP853 at rtol 1e-10 (which also runs through the general
    ``plant.dynamics``, not the RK4 hot path). Start with a 0.01 rad spring deflection so the fastest
    joint modes are excited, not only the smooth tracking motion.

    Stated tolerance (measured errors in brackets):
      scara2, PD of 5.7, T = 2 ms, 0.4 s, h·|λ| = 0.39: |Δq| <= 3e-5 rad [8.9e-6], |Δv| <= 1e-2 rad/s [3.5e-3,
        i.e. 1e-3 of the 3.3 rad/s elastic oscillation], |Δu| <= 1.2 N m [0.40 of 281 N m];
      panda, PD + gravity, T = 1 ms, 0.3 s, h·|λ| = 0.26: |Δq| <= 5e-7 rad [1.4e-7], |Δv| <= 5e-5 rad/s [1.4e-5],
        |Δu| <= 2e-4 N m [5.9e-5].
    Without the kick the agreement is ~1e-8 rad / 1e-6 rad/s. The error is 4th order: doubling the substeps
    divides it by ~16."""
    if case == "scara2":
        plant, n, T, dur = scara, 2, T_THESIS, 0.4
        ref, make = square, (lambda: MotorPD(scara))
        x0 = plant.state(ref(0.0).q, None, ref(0.0).q + 0.01)
        tol_q, tol_v, tol_u, substeps = 3e-5, 1e-2, 1.2, 2
    else:
        plant, q0, ref = panda
        n, T, dur = 7, 0.001, 0.3
        make = lambda: PDGravity(plant, kp=400.0, kv=60.0)  # noqa: E731
        x0 = plant.state(q0, None, plant.state(q0)[14:21] + 0.01)
        tol_q, tol_v, tol_u, substeps = 5e-7, 5e-5, 2e-4, 1
    fast = simulate(plant, make(), ref, duration=dur, sample_time=T, x0=x0)
    good = simulate(plant, make(), ref, duration=dur, sample_time=T, x0=x0, method="reference")
    assert fast.meta["substeps"] == substeps and fast.meta["method"] == "rk4"
    assert good.meta["method"] == "reference"
    lam = fast.meta["fastest_mode"]
    assert lam == pytest.approx(389.15 if case == "scara2" else 263.38, abs=0.01)
    assert T / substeps * lam <= RK4_STEP_FACTOR
    assert np.all(np.isfinite(fast.x)) and fast.status == "ok"
    dx = np.abs(fast.x - good.x)
    pos = np.r_[0:n, 2 * n:3 * n]
    vel = np.r_[n:2 * n, 3 * n:4 * n]
    assert dx[:, pos].max() <= tol_q
    assert dx[:, vel].max() <= tol_v
    assert np.abs(fast.u - good.u).max() <= tol_u
    # the run is not trivial: the kick deflects the joints and the arm moves
    assert np.degrees(np.abs(good.q1 - good.q2)).max() > 0.5
    # 4th-order convergence toward the reference
    errs = [np.abs(simulate(plant, make(), ref, duration=dur, sample_time=T, x0=x0, substeps=m).x - good.x).max()
            for m in (2 * substeps, 4 * substeps)]
    assert dx.max() / errs[0] == pytest.approx(16, rel=0.25)
    assert errs[0] / errs[1] == pytest.approx(16, rel=0.25)


# ============================================================================ measurement enforcement
class Cheater(Law):
    """Declares only the motor signals but reads a link position."""

    measures = frozenset({"q2", "v2"})

    def __call__(self, t, y, ref):
        return 100.0 * (ref.q - y.q1)


def test_motor_only_law_reading_a_link_state_fails_clearly(scara, square):
    with pytest.raises(MeasurementError, match=r"Cheater read signal 'q1'.*measures only \['q2', 'v2'\]"):
        simulate(scara, Cheater(), square, duration=0.1)


def test_law_sees_exactly_the_signals_it_declares(scara, square):
    seen = []

    class Spy(Law):
        measures = frozenset({"q2", "v2", "a2"})

        def __call__(self, t, y, ref):
            seen.append(set(y.values))
            return np.zeros(2)

    simulate(scara, Spy(), square, duration=0.01)
    assert seen and all(s == {"q2", "v2", "a2"} for s in seen)


def test_observer_reading_undeclared_signal_fails(scara, square):
    class Peeker:
        measures = frozenset({"q2"})

        def update(self, t, y, u):
            return Estimate(y.v1, y.q2)

    with pytest.raises(MeasurementError, match=r"Peeker read signal 'v1'"):
        simulate(scara, MotorPD(scara), square, duration=0.01, observer=Peeker())


@pytest.mark.parametrize("measures, match", [
    (frozenset({"q2", "q3"}), r"must declare `measures`.*'q3'"),
    (None, r"must declare `measures`.*None"),
    ("q2", r"must declare `measures`"),
])
def test_unknown_or_missing_signal_declaration_is_a_config_error(scara, square, measures, match):
    law = MotorPD(scara)
    law.measures = measures
    with pytest.raises(ConfigError, match=match):
        simulate(scara, law, square, duration=0.01)


# ============================================================================ PD baseline on the square
def test_pd_baseline_on_the_thesis_square_is_pinned(square_pd_result):
    """ch5.square_pd: SCARA of Table 2.2, literal quintic square of 5.7, motor PD Kp = 100, Kv = 2 read at
    link level (u = G Kp (q1d - q2) + G Kv (dq1d - dq2)), T = 2 ms, ideal sensors.

    Thesis R1 (5.7, Fig. 5.4): "the maximum link position tracking errors are quite large (almost 2.0°),
    and the maximum tracking errors in Cartesian space are 1.0e-3 m". flexarm gets 0.52/0.45° and
    4.4e-3 m; the thesis pair is self-inconsistent on this arm (1e-3 m is ~0.1-0.2° of joint error,
    THESIS_NOTES), so neither number can be matched with the other: we pin flexarm's own values."""
    res = square_pd_result
    m = res.metrics()
    assert m["status"] == "ok" and m["duration"] == pytest.approx(1.6)
    rel = 0.02
    assert m["max_link_error_deg"] == pytest.approx([0.5166, 0.4521], rel=rel)
    assert m["rms_link_error_deg"] == pytest.approx([0.2412, 0.2209], rel=rel)
    assert m["max_cartesian_error_m"] == pytest.approx(4.407e-3, rel=rel)
    assert m["max_abs_u"] == pytest.approx([89.24, 34.76], rel=rel)
    # the PD is stable (R1) and the errors are the PD's, far below the thesis "almost 2.0 deg"
    assert max(m["max_link_error_deg"]) < 1.0
    assert res.meta["substeps"] == 2 and res.meta["sample_time"] == T_THESIS
    # the Cartesian figure is the end-point distance of the planar 2R arm (l1 = 0.435, l2 = 0.265 m)
    fk = lambda q: np.c_[0.435 * np.cos(q[:, 0]) + 0.265 * np.cos(q[:, 0] + q[:, 1]),  # noqa: E731
                         0.435 * np.sin(q[:, 0]) + 0.265 * np.sin(q[:, 0] + q[:, 1])]
    cart = np.linalg.norm(fk(res.q1) - fk(res.ref["q"]), axis=1).max()
    assert m["max_cartesian_error_m"] == pytest.approx(cart, rel=1e-9)


# ============================================================================ bad input
class Slow(Law):
    measures = frozenset({"q2", "v2"})
    max_sample_time = 0.001

    def __call__(self, t, y, ref):
        return np.zeros(2)


class WrongSize(Law):
    measures = frozenset({"q2"})

    def __call__(self, t, y, ref):
        return np.zeros(3)


@pytest.mark.parametrize("kwargs, match", [
    ({"sample_time": 0.0}, r"sample_time must be a finite number > 0"),
    ({"sample_time": -0.002}, r"sample_time must be a finite number > 0"),
    ({"sample_time": float("nan")}, r"sample_time must be a finite number > 0"),
    ({"sample_time": float("inf")}, r"sample_time must be a finite number > 0"),
    ({"duration": 1.7}, r"duration 1.7 s is longer than the reference \(1.5999+ s\)"),
    ({"duration": 0.0}, r"duration must be a finite number > 0"),
    ({"duration": float("nan")}, r"duration must be a finite number > 0"),
    ({"x0": np.zeros(6)}, r"x0 must be a finite state of shape \(8,\)"),
    ({"x0": np.full(8, np.nan)}, r"x0 must be a finite state"),
    ({"torque_limit": [10.0, 10.0, 10.0]}, r"torque_limit must be a scalar or \(2,\)"),
    ({"torque_limit": [10.0, float("nan")]}, r"torque_limit must be finite and > 0"),
    ({"torque_limit": 0.0}, r"torque_limit must be finite and > 0"),
    ({"substeps": 0}, r"substeps must be a positive integer"),
    ({"substeps": 2.5}, r"substeps must be a positive integer"),
    ({"method": "euler"}, r"method must be 'rk4' or 'reference'"),
    ({"on_divergence": "ignore"}, r"on_divergence must be 'raise' or 'return'"),
    ({"sensors": Sensors(noise={"v2": [0.1, 0.1, 0.1]})}, r"noise\['v2'\] must be a scalar or \(2,\)"),
])
def test_bad_simulate_arguments(scara, square, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        simulate(scara, MotorPD(scara), square, **kwargs)


def test_reference_with_the_wrong_number_of_joints(scara):
    with pytest.raises(ConfigError, match=r"the reference has 1 joints, the plant 2"):
        simulate(scara, MotorPD(scara), rest_to_rest(0.0, 1.0, 1.0))


def test_law_returning_the_wrong_size(scara, square):
    with pytest.raises(ConfigError, match=r"WrongSize returned u of shape \(3,\), expected \(2,\)"):
        simulate(scara, WrongSize(), square, duration=0.01)


def test_sample_time_the_law_cannot_run_at(scara, square):
    with pytest.raises(ConfigError, match=r"Slow declares it cannot run slower than max_sample_time = 0.001 s"):
        simulate(scara, Slow(), square, sample_time=0.002)
    assert simulate(scara, Slow(), square, sample_time=0.001, duration=0.01).status == "ok"


@pytest.mark.parametrize("make, match", [
    (lambda p: MotorPD(p, kp=float("nan")), r"kp of joint 'joint1' is nan"),
    (lambda p: MotorPD(p, kv=[2.0, float("nan")]), r"kv of joint 'joint2' is nan"),
    (lambda p: MotorPD(p, kp=[100.0, 100.0, 100.0]), r"kp has shape \(3,\)"),
    (lambda p: MotorPD(p, kp=-1.0), r"kp of joint 'joint1' is -1.0; it must be finite and > 0"),
    (lambda p: PDGravity(p, kp=float("nan"), kv=1.0), r"kp of joint 'joint1' is nan"),
    (lambda p: PDGravity(p, kp=1.0, kv=float("inf")), r"kv of joint 'joint1' is inf"),
])
def test_bad_gains(scara, make, match):
    with pytest.raises(ConfigError, match=match):
        make(scara)


# ============================================================================ divergence
def test_divergence_raises_with_time_joint_and_partial_result(scara, square):
    """MotorPD read as motor-shaft torque (link gains G²Kp, G²Kv) at 2 ms blows up in a few samples."""
    G = scara.gear_ratio
    with pytest.raises(DivergenceError) as info:
        simulate(scara, MotorPD(scara, kp=100 * G, kv=2 * G), square)
    e = info.value
    msg = str(e)
    assert "simulation diverged at t = 0.0160 s" in msg and "joint 'joint1'" in msg
    assert "the last finite state at t = 0.0140 s" in msg
    assert e.time == pytest.approx(0.016) and e.joint == 0
    res = e.result
    assert isinstance(res, Result) and res.status == "diverged"
    assert len(res.t) == 8 and res.t[-1] == pytest.approx(0.014)
    for arr in (res.x, res.u, res.ee, *res.y.values(), *res.ref.values()):
        assert len(arr) == 8 and np.all(np.isfinite(arr))
    div = res.meta["divergence"]
    assert div["time"] == pytest.approx(0.016) and div["joint"] == "joint1" and div["signal"] in ("q1", "v1",
                                                                                                    "q2", "v2")
    assert np.abs(res.x).max() > 1e3  # it was really running away
    # on_divergence="return": the same partial result, no exception
    back = simulate(scara, MotorPD(scara, kp=100 * G, kv=2 * G), square, on_divergence="return")
    assert back.status == "diverged" and np.array_equal(back.x, res.x) and np.array_equal(back.u, res.u)
    assert back.meta["divergence"]["message"] == msg
    assert back.metrics()["status"] == "diverged"


def test_non_finite_torque_is_reported_as_the_laws(scara, square):
    class Broken(Law):
        measures = frozenset({"q2"})

        def __call__(self, t, y, ref):
            return np.array([0.0, np.nan]) if t >= 0.01 - 1e-12 else np.zeros(2)

    with pytest.raises(DivergenceError, match=r"t = 0.0100 s: Broken returned a non-finite torque \(u of joint "
                                              r"'joint2'\)") as info:
        simulate(scara, Broken(), square)
    assert info.value.joint == 1 and info.value.result.meta["divergence"]["signal"] == "u"


@pytest.mark.parametrize("method", ["rk4", "reference"])
def test_non_finite_plant_is_divergence_for_both_integrators(scara, square, method):
    """A NaN disturbance torque from t > 0.0501 s on: both integrators report divergence at the next
    sample (the adaptive one used to hang forever on a NaN first derivative, and to return a state at
    an earlier time when its step collapsed)."""
    d = TorqueDisturbance(lambda t: np.array([np.nan, 0.0]) if t > 0.0501 else np.zeros(2))
    with time_limit(30), pytest.raises(DivergenceError, match=r"diverged at t = 0.0520 s.*joint 'joint1'"):
        simulate(scara, MotorPD(scara), square, duration=0.1, method=method, disturbances=[d])
    loop = ClosedLoop(scara, MotorPD(scara), square, sample_time=T_THESIS, sensors=Sensors(), disturbances=[d],
                      method="reference")
    x = scara.state(square(0.0).q)
    with time_limit(30):
        assert np.all(np.isnan(loop.advance(25, x, np.zeros(2))))  # NaN in mid-sample: solver gives up
        assert np.all(np.isnan(loop.advance(26, x, np.zeros(2))))  # NaN at the start of the sample


# ============================================================================ torque saturation
def test_torque_limit_clips_and_the_logged_torque_is_the_applied_one(scara, square):
    limit = np.array([40.0, 20.0])
    res = simulate(scara, MotorPD(scara), square, torque_limit=limit)
    assert np.all(np.abs(res.u) <= limit)
    assert np.allclose(np.abs(res.u).max(axis=0), limit)  # the limit is reached on both joints
    # what the law asked for, from the logged measurements: the logged u is its clipped value
    law = MotorPD(scara)
    raw = np.array([law.kp_link * (res.ref["q"][k] - res.y["q2"][k]) + law.kv_link * (res.ref["dq"][k] - res.y["v2"][k])
                    for k in range(len(res.t))])
    assert np.abs(raw).max(axis=0)[0] > 1.5 * limit[0]
    np.testing.assert_array_equal(res.u, np.clip(raw, -limit, limit))
    # ... and it is the torque that drove the plant: re-integrate each sample from the logged state
    h = T_THESIS / res.meta["substeps"]
    for k in (0, 150, 400, 700):
        x = res.x[k]
        f = lambda z: scara.dynamics(z, res.u[k])  # noqa: B023,E731
        for _ in range(res.meta["substeps"]):
            k1 = f(x)
            k2 = f(x + 0.5 * h * k1)
            k3 = f(x + 0.5 * h * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(x, res.x[k + 1], rtol=0, atol=1e-12 * (1 + np.abs(x)).max())
    unclipped = simulate(scara, MotorPD(scara), square)
    assert res.metrics()["max_link_error_deg"][0] > 1.5 * unclipped.metrics()["max_link_error_deg"][0]


# ============================================================================ Result
def test_save_load_round_trip_is_exact(square_pd_result, tmp_path):
    res = square_pd_result
    path = res.save(tmp_path / "sub" / "run.npz")
    back = Result.load(path)
    for name in ("t", "x", "u", "ee", "ee_ref"):
        a, b = getattr(res, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert res.ref.keys() == back.ref.keys() and res.y.keys() == back.y.keys()
    for key in res.ref:
        assert np.array_equal(res.ref[key], back.ref[key])
    for key in res.y:
        assert np.array_equal(res.y[key], back.y[key])
    assert back.meta == json.loads(json.dumps(res.meta))
    assert back.metrics() == res.metrics()
    assert not list((tmp_path / "sub").glob("*.tmp"))  # atomic write left no temp file


def test_corrupted_file_fails_the_integrity_check(square_pd_result, tmp_path):
    path = square_pd_result.save(tmp_path / "run.npz")
    raw = path.read_bytes()
    # flip one bit inside the compressed data of the state array
    bad = bytearray(raw)
    bad[len(raw) // 3] ^= 0x01
    (tmp_path / "flip.npz").write_bytes(bytes(bad))
    with pytest.raises(ConfigError, match=r"flip.npz: .*corrupted"):
        Result.load(tmp_path / "flip.npz")
    # edit one array value and rewrite a well-formed archive with the original header (SHA-256 of before)
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["x"] = arrays["x"].copy()
    arrays["x"][100, 1] += 1e-12
    np.savez_compressed(tmp_path / "edit.npz", **arrays)
    with pytest.raises(ConfigError, match=r"edit.npz: integrity check failed \(SHA-256 mismatch\)"):
        Result.load(tmp_path / "edit.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file at all")
    with pytest.raises(ConfigError, match=r"junk.npz"):
        Result.load(tmp_path / "junk.npz")


def test_metrics_over_windows(square_pd_result):
    res = square_pd_result
    whole = res.metrics()
    first, second = res.metrics(0.0, 0.8), res.metrics(0.8, 1.6)
    assert first["duration"] == pytest.approx(0.8) and second["duration"] == pytest.approx(0.8)
    np.testing.assert_allclose(np.maximum(first["max_link_error_deg"], second["max_link_error_deg"]),
                               whole["max_link_error_deg"], rtol=1e-15)
    assert max(first["max_cartesian_error_m"], second["max_cartesian_error_m"]) == whole["max_cartesian_error_m"]
    # a window by hand: samples with 0.3 <= t <= 0.5
    sel = slice(150, 251)
    w = res.metrics(0.3, 0.5)
    e = np.degrees(res.link_error[sel])
    np.testing.assert_allclose(w["max_link_error_deg"], np.abs(e).max(axis=0), rtol=1e-15)
    np.testing.assert_allclose(w["rms_link_error_deg"], np.sqrt((e**2).mean(axis=0)), rtol=1e-14)
    np.testing.assert_allclose(w["max_abs_u"], np.abs(res.u[sel]).max(axis=0), rtol=1e-15)
    np.testing.assert_allclose(w["rms_du"], np.sqrt((np.diff(res.u[sel], axis=0) ** 2).mean(axis=0)), rtol=1e-14)
    with pytest.raises(ConfigError, match=r"no samples in the window"):
        res.metrics(2.0, 3.0)


def test_observer_estimates_appear_in_the_metrics(scara, square):
    """An observer run beside the law is logged as observer.q1_hat/v1_hat and scored by metrics()."""
    class Offset:
        measures = frozenset({"q1", "v1"})

        def update(self, t, y, u):
            return Estimate(y.q1 + 0.01, y.v1)

    res = simulate(scara, MotorPD(scara), square, duration=0.2, observer=Offset())
    assert res.internals["observer.q1_hat"].shape == (101, 2)
    m = res.metrics()
    assert m["max_observer_q1_error_deg"] == pytest.approx([np.degrees(0.01)] * 2, rel=1e-9)
    assert m["max_observer_v1_error"] == pytest.approx([0.0, 0.0], abs=1e-15)


def test_plot_has_the_expected_axes(square_pd_result, scara, square, tmp_path):
    import matplotlib.pyplot as plt

    fig = square_pd_result.plot(tmp_path / "fig.png")
    try:
        titles = [ax.get_title() for ax in fig.axes]
        assert len(fig.axes) == 4
        assert titles == ["link tracking error e = q1 - q1d", "motor torque u (link level)",
                          "joint deflection q1 - q2", "end-point path (x-y)"]
        assert len(fig.axes[0].lines) == 2  # one line per joint
        np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), np.degrees(square_pd_result.link_error[:, 1]))
        assert "MotorPD" in fig._suptitle.get_text() and "2 ms" in fig._suptitle.get_text()
        assert (tmp_path / "fig.png").stat().st_size > 10_000
    finally:
        plt.close(fig)

    class Logging(MotorPD):
        def internals(self):
            return {"V": np.array([1.0])}

    res = simulate(scara, Logging(scara), square, duration=0.1)
    fig = res.plot()
    try:
        assert len(fig.axes) == 6 and fig.axes[4].get_title() == "V" and not fig.axes[5].axison
    finally:
        plt.close(fig)


def test_one_period_is_the_exact_zero_order_hold_map():
    """The ZOH map of the linear one-link plant from the matrix exponential equals the simulator's one
    period (the reference integrator and RK4 both), i.e. the runner really holds u over the sample."""
    p = thesis.one_link()
    t = thesis.TABLE_2_1
    Ja, Ks, Jm, Da, Dm = 0.618, t["Ks"], t["Jm"], t["Da"], t["Dm"]
    A = np.array([[0, 1, 0, 0], [-Ks / Ja, -Da / Ja, Ks / Ja, 0], [0, 0, 0, 1], [Ks / Jm, 0, -Ks / Jm, -Dm / Jm]])
    B = np.array([0, 0, 0, 1 / Jm])
    T = T_THESIS
    E = scipy.linalg.expm(np.block([[A, B[:, None]], [np.zeros((1, 5))]]) * T)
    Ad, Bd = E[:4, :4], E[:4, 4]
    x = np.array([0.01, 0.2, -0.02, 0.5])
    u = np.array([3.0])
    # RK4 with one step (h·|λ| = 0.35): local error ~ (h|λ|)^5/120 ≈ 5e-5 of the ~5 rad/s oscillation;
    # with 8 steps over the same period ~8^4 times smaller (measured: 1.4e-4 and 3.1e-8 rad/s)
    for method, substeps, tol in (("reference", None, 1e-10), ("rk4", None, 3e-4), ("rk4", 8, 8e-8)):
        loop = ClosedLoop(p, ZeroTorque(1), rest_to_rest(0.0, 0.0, 1.0), sample_time=T, sensors=Sensors(),
                          method=method, substeps=substeps)
        np.testing.assert_allclose(loop.advance(3, x, u), Ad @ x + Bd * u[0], rtol=0, atol=tol)


@pytest.mark.parametrize("name", ["panda", "kinova"])
def test_pd_gravity_is_the_tomei_law(name):
    """PDGravity's stacked u = K z (one Pinocchio pass: ∂G/∂q, with G left in data.g) equals the law as
    written, u = Kp(q2d - q2) + Kv(q̇2d - q̇2) + G(q1d), q2d = q1d + Ks⁻¹G, q̇2d = q̇1d + Ks⁻¹ ∂G/∂q q̇1d,
    with G and ∂G/∂q taken separately (kinova: continuous joints, cos/sin configuration)."""
    import pinocchio as pin

    from flexarm import load
    from flexarm.flexjoint import FlexibleJointArm, stiffness_for_frequency
    from flexarm.signals import ReferenceSample
    from flexarm.sim.loop import measurement

    arm = load(name)
    fj = FlexibleJointArm(arm, stiffness=stiffness_for_frequency(arm, 60.0, 0.5), rotor_inertia=0.5)
    rng = np.random.default_rng(11)
    kp, kv = rng.uniform(100, 500, fj.n), rng.uniform(5, 50, fj.n)
    law = PDGravity(fj, kp=kp, kv=kv)
    for _ in range(5):
        q1d, dq1d, q2, v2 = (rng.normal(size=fj.n) for _ in range(4))
        ref = ReferenceSample(0.0, q1d, dq1d, *(np.zeros(fj.n) for _ in range(3)))
        G = arm.G(q1d)
        dG = pin.computeGeneralizedGravityDerivatives(arm.model, arm.model.createData(), arm.config(q1d))
        if name == "kinova":  # derivatives in the angle coordinates by central differences of G
            h = 1e-6
            dG = np.column_stack([(arm.G(q1d + h * e) - arm.G(q1d - h * e)) / (2 * h) for e in np.eye(fj.n)])
        q2d, dq2d = q1d + G / fj.stiffness, dq1d + dG @ dq1d / fj.stiffness
        want = kp * (q2d - q2) + kv * (dq2d - v2) + G
        got = law(0.0, measurement(0.0, {"q2": q2, "v2": v2}, "PDGravity"), ref)
        tol = 1e-12 if name == "panda" else 1e-6
        np.testing.assert_allclose(got, want, rtol=0, atol=tol * (1 + np.abs(want).max()))
