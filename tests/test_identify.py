"""flexarm.identify: data sets and loaders, excitation design, simulated experiments, estimators (issue #19).

Realistic sensing in these tests (:func:`flexarm.identify.experiment.realistic_sensors`): 1 kHz, motor encoders
2^17 counts per motor revolution (through G_r), link encoders 2^20 counts per revolution, white motor-torque
noise of 0.2 % of the URDF effort limit per joint (4 / 2 N m on the SCARA), velocities and accelerations
formed by the estimators from the positions (zero-phase Butterworth, central differences, decimation).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import flexarm
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis, with_drives
from flexarm.identify import data as iddata
from flexarm.identify.estimators import (
    Preprocessing,
    drive_ls,
    flexible_ls,
    is_physical,
    link_ls,
    physical_ls,
    relative_errors,
    residuals,
)
from flexarm.identify.excitation import (
    FourierExcitation,
    check_limits,
    condition_number,
    design_excitation,
    random_excitation,
)
from flexarm.identify.experiment import run_experiment
from flexarm.sim import Sensors


@pytest.fixture(scope="module")
def scara():
    return thesis.scara2()


@pytest.fixture(scope="module")
def scara_ref(scara):
    return random_excitation(scara.arm, plant=scara, seed=0)


@pytest.fixture(scope="module")
def scara_exact(scara, scara_ref):
    return run_experiment(scara, scara_ref, sensors=Sensors())


@pytest.fixture(scope="module")
def scara_real(scara, scara_ref):
    return run_experiment(scara, scara_ref, seed=1)


@pytest.fixture(scope="module")
def scara_validation(scara):
    return run_experiment(scara, random_excitation(scara.arm, plant=scara, seed=5), seed=2)


@pytest.fixture(scope="module")
def panda():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # with_drives: the URDF damping dropped, torque classes extrapolated
        return with_drives(flexarm.load("panda"))


# ---------------------------------------------------------------------------- data set and loaders
def _small(n=2, N=50):
    t = np.arange(N) * 0.01
    rng = np.random.default_rng(0)
    return iddata.IdentificationData(t=t, q2=rng.standard_normal((N, n)), u=rng.standard_normal((N, n)),
                                     q1=rng.standard_normal((N, n)), joint_names=[f"j{i}" for i in range(n)])


def test_data_set_checks_its_signals():
    d = _small()
    assert d.sample_time == pytest.approx(0.01) and d.n == 2 and d.N == 50
    with pytest.raises(ConfigError, match="signal u has shape"):
        iddata.IdentificationData(t=d.t, q2=d.q2, u=d.u[:, :1], joint_names=d.joint_names)
    bad = d.q2.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ConfigError, match=r"signal q2 of joint 'j1' is nan at t = 0\.03"):
        iddata.IdentificationData(t=d.t, q2=bad, u=d.u, joint_names=d.joint_names)
    t = d.t.copy()
    t[10] += 0.004
    with pytest.raises(ConfigError, match="uniformly sampled"):
        iddata.IdentificationData(t=t, q2=d.q2, u=d.u, joint_names=d.joint_names)
    with pytest.raises(ConfigError, match="needs the signal tau"):
        d.require("tau", who="link_ls")


def test_csv_round_trip_and_missing_column(tmp_path):
    d = _small()
    path = d.save(tmp_path / "log.csv")
    back = iddata.load(path, joint_names=("j0", "j1"))
    for sig in ("q2", "u", "q1"):
        np.testing.assert_array_equal(getattr(back, sig), getattr(d, sig))
    np.testing.assert_array_equal(back.t, d.t)
    assert back.v1 is None
    # a hand-written real-format log: comments, the documented columns, one joint's torque missing
    text = "# my arm, 100 Hz\nt,q2_j0,q2_j1,u_j0\n" + "\n".join(f"{k * 0.01},{k},{2 * k},{-k}" for k in range(5))
    (tmp_path / "arm.csv").write_text(text)
    with pytest.raises(ConfigError, match="missing column 'u_j1'"):
        iddata.load(tmp_path / "arm.csv")
    with pytest.raises(ConfigError, match="does not exist"):
        iddata.load(tmp_path / "nope.csv")
    with pytest.raises(ConfigError, match="suffix"):
        d.save(tmp_path / "log.txt")


# ---------------------------------------------------------------------------- excitation
def test_fourier_excitation_derivatives_are_exact():
    ref = FourierExcitation([0.1, -0.2], [[0.3, -0.1, 0.05], [0.2, 0.1, -0.3]], [[0.1, 0.2, 0.0], [-0.2, 0.0, 0.1]],
                            base_frequency=0.5, periods=2)
    assert ref.duration == pytest.approx(4.0) and ref.bandwidth == pytest.approx(1.5)
    ts = np.linspace(0.0, 4.0, 40001)
    s = ref.sample(ts)
    h = ts[1] - ts[0]
    keys = ("q", "dq", "ddq", "d3q", "d4q")
    for k in range(4):  # every derivative is the central difference of the one below (to O(h²))
        scale = np.abs(s[keys[k + 1]]).max()
        np.testing.assert_allclose(np.gradient(s[keys[k]], h, axis=0)[2:-2], s[keys[k + 1]][2:-2], atol=1e-6 * scale)
    np.testing.assert_allclose(ref(1.3).ddq, s["ddq"][13000], atol=1e-12)
    np.testing.assert_allclose(s["q"][0], s["q"][20000], atol=1e-12)  # periodic


def test_designed_excitation_beats_random_and_respects_limits(scara):
    design = design_excitation(scara.arm, plant=scara, iterations=8, starts=3, seed=0)
    random = [condition_number(random_excitation(scara.arm, plant=scara, seed=s), scara.arm) for s in range(8)]
    # stated factor: the optimised κ is at least 2x below the median random Fourier series of the same
    # bandwidth (5 harmonics of 0.2 Hz), scaled to the same limits
    assert design.condition < np.median(random) / 2.0
    use = check_limits(design.reference, scara.arm, plant=scara, points=2000)
    for kind in ("position", "velocity", "effort"):
        assert np.all(use[kind] <= 0.8 + 1e-9), (kind, use[kind])  # margin 0.8 of every URDF limit


def test_panda_excitation_respects_every_limit(panda):
    design = design_excitation(panda.arm, plant=panda, harmonics=3, starts=2, iterations=1, criterion_samples=20)
    use = check_limits(design.reference, panda.arm, plant=panda, points=1500)
    for kind in ("position", "velocity", "effort"):
        assert np.all(use[kind] <= 0.8 + 1e-9), (kind, use[kind])
    lo, hi = panda.arm.position_limits
    q = design.reference.sample(np.linspace(0, design.reference.duration, 3000))["q"]
    assert np.all(q >= lo) and np.all(q <= hi)


# ---------------------------------------------------------------------------- estimators, noiseless
def _max_errors(estimate, truth):
    return {k: max(v) for k, v in relative_errors(estimate, truth).items()}


def test_scara_noiseless_recovery_is_exact(scara, scara_exact):
    """Exact accelerations (the plant's own dynamics at the logged states): every estimator is exact."""
    assert scara_exact.meta["exact"]
    truth = scara_exact.meta["truth"]
    for est in (flexible_ls(scara_exact, scara.arm), flexible_ls(scara_exact, scara.arm, method="wls"),
                physical_ls(scara_exact, scara.arm)):
        errs = _max_errors(est, truth)
        assert set(errs) == {"stiffness", "rotor_inertia", "motor_damping", "link_damping", "base_parameters"}
        assert max(errs.values()) < 1e-6, (est.method, errs)
    est = drive_ls(scara_exact)
    assert max(_max_errors(est, truth).values()) < 1e-6
    # the two-step route: Ks from the motor side, then the rigid link side on τ_J = Ks (q2 - q1)
    link = link_ls(scara_exact, scara.arm, stiffness=est.stiffness)
    assert max(_max_errors(link, truth).values()) < 1e-6


def test_panda_noiseless_recovery_is_exact(panda):
    ref = random_excitation(panda.arm, plant=panda, harmonics=3, seed=0, periods=0.3)
    d = run_experiment(panda, ref, sensors=Sensors(), sample_time=0.002)
    est = physical_ls(d, panda.arm)
    errs = _max_errors(est, d.meta["truth"])
    assert max(errs.values()) < 1e-6, errs
    assert est.settings["status"] == "ls_physical" and is_physical(est.pi)
    assert len(est.base_parameters) == panda.arm.base_parameters().size == 43


# ---------------------------------------------------------------------------- estimators, realistic sensing
def test_scara_realistic_sensing_within_tolerances(scara, scara_real, scara_validation):
    truth = scara_real.meta["truth"]
    assert not scara_real.meta["exact"]
    ls = flexible_ls(scara_real, scara.arm, method="wls")
    errs = _max_errors(ls, truth)
    # stated tolerances: Ks and π_b within 2 %, Jm, Dm, D within 5 %
    assert errs["stiffness"] < 0.02 and errs["base_parameters"] < 0.02, errs
    assert errs["rotor_inertia"] < 0.05 and errs["motor_damping"] < 0.05 and errs["link_damping"] < 0.05, errs
    # standard deviations are of the size of the actual errors (within a factor 10 either way for Ks)
    err_ks = np.abs(ls.stiffness - truth["stiffness"])
    assert np.all(ls.group_std("stiffness") > 0) and np.all(err_ks < 10 * ls.group_std("stiffness") + 1e-9)
    phys = physical_ls(scara_real, scara.arm)
    assert is_physical(phys.pi)
    scara.arm.with_dynamic_parameters(phys.pi)  # accepted as a rigid arm
    v_ls = residuals(ls, scara_validation, scara.arm)["relative"]
    v_ph = residuals(phys, scara_validation, scara.arm)["relative"]
    assert v_ph <= v_ls * (1 + 1e-6), (v_ph, v_ls)
    assert v_ls < 0.05


def test_estimators_refuse_bad_input(scara, scara_real):
    no_link = iddata.IdentificationData(t=scara_real.t, q2=scara_real.q2, u=scara_real.u,
                                        joint_names=scara_real.joint_names)
    with pytest.raises(ConfigError, match="needs link positions q1"):
        flexible_ls(no_link, scara.arm)
    with pytest.raises(ConfigError, match="method must be 'ls' or 'wls'"):
        flexible_ls(scara_real, scara.arm, method="ml")
    with pytest.raises(ConfigError, match="joint torques"):
        link_ls(scara_real, scara.arm)
    with pytest.raises(ConfigError, match="cutoff"):
        Preprocessing(cutoff=-1.0)
    wrong = iddata.IdentificationData(t=scara_real.t, q2=scara_real.q2, u=scara_real.u, joint_names=("a", "b"))
    with pytest.raises(ConfigError, match="are not the arm's"):
        flexible_ls(wrong, scara.arm)


# ---------------------------------------------------------------------------- outputs: model, report, CLI
def test_identified_plant_is_the_truth_on_noiseless_data(scara, scara_exact):
    from flexarm.identify.report import identified_plant

    est = physical_ls(scara_exact, scara.arm)
    model = identified_plant(est, scara.arm, gear_ratio=scara.gear_ratio)
    for name in ("stiffness", "rotor_inertia", "link_damping", "motor_damping"):
        np.testing.assert_allclose(getattr(model, name), getattr(scara, name), rtol=1e-6)
    rng = np.random.default_rng(3)
    for _ in range(3):  # the same link dynamics at any state: M, C, G agree
        q, v = rng.uniform(-3, 3, 2), rng.standard_normal(2)
        np.testing.assert_allclose(model.arm.M(q), scara.arm.M(q), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(model.arm.nle(q, v), scara.arm.nle(q, v), rtol=1e-6, atol=1e-8)
    ls = flexible_ls(scara_exact, scara.arm)
    ls_bad = type(ls)(ls.names, ls.groups, -np.abs(ls.values), ls.std, "ls", {}, 1.0, 10, ls.base, ls.pi)
    with pytest.raises(ConfigError, match="not physical"):
        identified_plant(ls_bad, scara.arm)


def test_cli_identify_simulated_json(tmp_path, capsys):
    import json

    from flexarm.cli import main

    rc = main(["identify", "--robot", "scara2", "--periods", "1", "--iterations", "1", "--out", str(tmp_path),
               "--json", "--no-plots"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    rel = out["relative_error"]
    assert len(rel["stiffness"]) == len(rel["rotor_inertia"]) == 2 and len(rel["base_parameters"]) == 4
    assert max(rel["stiffness"]) < 0.02 and max(rel["base_parameters"]) < 0.02 and max(rel["rotor_inertia"]) < 0.05
    assert out["estimates"]["wls"]["stiffness"]["std"][0] > 0
    assert out["validation"]["physical"]["relative"] <= out["validation"]["wls"]["relative"] * (1 + 1e-6)
    assert (tmp_path / "identify_scara2" / "report.json").is_file()


def test_cli_identify_reads_a_data_file(tmp_path, capsys, scara_real, scara_validation):
    import json

    from flexarm.cli import main

    scara_real.save(tmp_path / "log.csv")
    scara_validation.save(tmp_path / "val.csv")
    rc = main(["identify", "--robot", "scara2", "--data", str(tmp_path / "log.csv"), "--validation",
               str(tmp_path / "val.csv"), "--out", str(tmp_path), "--json", "--no-plots"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert "relative_error" not in out  # a file carries no truth
    Ks = np.array(out["estimates"]["physical"]["stiffness"]["values"])
    np.testing.assert_allclose(Ks, thesis.TABLE_2_2["Ks"], rtol=0.02)
    # user errors: one line, exit 2
    text = (tmp_path / "log.csv").read_text().splitlines()
    header = text[0].split(",")
    drop = header.index("u_joint2")
    (tmp_path / "bad.csv").write_text("\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != drop)
                                                for line in text[:200]))
    assert main(["identify", "--robot", "scara2", "--data", str(tmp_path / "bad.csv"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing column 'u_joint2'" in err[0]
    assert main(["identify", "--robot", "scara2", "--validation", "x.csv"]) == 2
    assert "--validation needs --data" in capsys.readouterr().err


def test_identify_then_control(scara, scara_real):
    """The chapter 5 motor-only law (sliding observer + tracking, the working configuration of
    flexarm.scenarios.ch5) built from the identified model tracks the thesis square within 2x of its error with
    the true model, and far better than with the thesis's '50 %' parameter set."""
    from flexarm.identify.report import identified_plant
    from flexarm.scenarios import ch5
    from flexarm.sim import simulate

    model = identified_plant(physical_ls(scara_real, scara.arm), scara.arm, gear_ratio=scara.gear_ratio)
    ref = ch5.square()
    err = {}
    for name, law in (("true", ch5.working_law(scara)), ("identified", ch5.working_law(model)),
                      ("50%", ch5.working_law(scara, P=ch5.scara_P(ch5.P_50PCT)))):
        res = simulate(scara, law, ref, sample_time=ch5.T, on_divergence="return")
        err[name] = max(res.metrics()["max_link_error_deg"]) if res.status == "ok" else np.inf
    assert err["identified"] < 2.0 * err["true"], err
    assert err["50%"] > 20 * err["identified"], err


@pytest.mark.slow
def test_panda_realistic_chain_within_tolerances(panda):
    """Design (3 harmonics, 5 s period) -> 10 s experiment at 1 kHz with realistic sensing -> WLS and the
    physically consistent solve -> validation on a second (random) trajectory."""
    from flexarm.identify.report import simulated_chain

    rep = simulated_chain(panda, periods=2, iterations=3)
    truth = rep.data.meta["truth"]
    for method in ("wls", "physical"):
        err = rep.relative_error[method]
        # stated tolerances: Ks within 3 %, Jm within 15 % (the wrist rotors are 0.004 kg m² behind 0.05 kg m²
        # links), π_b within 1 % in norm and 5 % per parameter (1 % floor)
        assert max(err["stiffness"]) < 0.03 and max(err["rotor_inertia"]) < 0.15, err
        pb = np.asarray(truth["base_parameters"])
        est = rep.estimates[method].base_parameters
        assert np.linalg.norm(est - pb) / np.linalg.norm(pb) < 0.01 and max(err["base_parameters"]) < 0.05
    assert is_physical(rep.best.pi)
    # the unconstrained WLS π_b is not physical here: the constrained fit may lose a little on validation data,
    # stated bound 0.1 % of the residual (seen: 2e-4 worse to 1e-4 better)
    assert rep.validation["physical"]["relative"] <= rep.validation["wls"]["relative"] * (1 + 1e-3)


def test_ros2_bag_loader(tmp_path, scara_real):
    """A bag written here with rosbags (sensor_msgs/JointState on /motor_states and /joint_states, the link topic
    at another rate) reads into the same data set type."""
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    JointState, Header = store.types["sensor_msgs/msg/JointState"], store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    d = scara_real.window(0.0, 0.5)
    names = ["joint2", "joint1", "gripper"]  # another order and an extra joint

    def message(t, pos, vel, eff):
        stamp = Time(sec=int(t), nanosec=round((t - int(t)) * 1e9))
        order = lambda x: np.array([x[1], x[0], 0.0])  # noqa: E731
        return JointState(header=Header(stamp=stamp, frame_id=""), name=names, position=order(pos),
                          velocity=order(vel), effort=order(eff))

    bag = tmp_path / "run"
    with Writer(bag, version=8) as writer:
        motor = writer.add_connection("/motor_states", JointState.__msgtype__, typestore=store)
        link = writer.add_connection("/joint_states", JointState.__msgtype__, typestore=store)
        for k, t in enumerate(d.t):
            writer.write(motor, int(t * 1e9), store.serialize_cdr(message(t, d.q2[k], d.v2[k], d.u[k]),
                                                                   JointState.__msgtype__))
            if k % 2 == 0:  # the link encoders at half the rate: interpolated onto the motor samples
                writer.write(link, int(t * 1e9), store.serialize_cdr(message(t, d.q1[k], d.v1[k], d.u[k]),
                                                                      JointState.__msgtype__))
    back = iddata.load_bag(bag, ("joint1", "joint2"))
    np.testing.assert_allclose(back.t, d.t, atol=1e-9)
    np.testing.assert_array_equal(back.q2, d.q2)
    np.testing.assert_array_equal(back.u, d.u)
    np.testing.assert_allclose(back.q1[::2], d.q1[::2], atol=1e-12)  # the link samples themselves
    np.testing.assert_allclose(back.q1[:-1], d.q1[:-1], atol=1e-4)  # linear interpolation in between
    with pytest.raises(ConfigError, match="missing topic '/torques'"):
        iddata.load_bag(bag, ("joint1", "joint2"), topics={**iddata.BAG_TOPICS, "/torques": {"effort": "tau"}})
    with pytest.raises(ConfigError, match="lacks joint 'joint3'"):
        iddata.load_bag(bag, ("joint1", "joint3"))


def test_physical_solve_is_a_projection_closer_to_the_truth(scara):
    """What holds of the physically consistent solve when the LS optimum is not physical (short, noisy SCARA data:
    0.4 s, torque noise 10x the default): the objective is ||A_w (P - P_LS)||², so the solve is the projection of
    P_LS onto the convex set of physical parameters in the metric W = A_wᵀA_w of the estimation data; the truth is
    in that set, hence ||P_phys - P_true||_W <= ||P_LS - P_true||_W (the non-expansiveness of a convex
    projection). On validation data no such bound exists in general (another metric, another noise); here the
    physical solve is better on validation by 23 % (asserted: not worse)."""
    from flexarm.identify.estimators import _flexible_system, _solve, prepare

    ref = random_excitation(scara.arm, plant=scara, seed=2, periods=0.4)
    d = run_experiment(scara, ref, seed=2, torque_noise=10 * 2e-3 * np.array([2000.0, 1000.0]))
    v = run_experiment(scara, random_excitation(scara.arm, plant=scara, seed=102, periods=0.4), seed=52)
    ls, ph = flexible_ls(d, scara.arm, method="wls"), physical_ls(d, scara.arm)
    assert ph.settings["status"] == "optimal" and is_physical(ph.pi)  # the constraints are active
    system = _flexible_system(scara.arm, prepare(d), ())
    P_ls, _, w, _ = _solve(system, "wls")
    np.testing.assert_allclose(P_ls, ls.values, rtol=1e-12)
    truth = d.meta["truth"]
    P_true = np.concatenate([truth[g] for g in ("stiffness", "base_parameters", "link_damping", "rotor_inertia",
                                                "motor_damping")])
    Aw = system.A * w[:, None]
    dist_ls, dist_ph = np.linalg.norm(Aw @ (ls.values - P_true)), np.linalg.norm(Aw @ (ph.values - P_true))
    assert dist_ph <= dist_ls * (1 + 1e-6), (dist_ph, dist_ls)  # seen 0.377 against 0.388
    v_ls, v_ph = residuals(ls, v, scara.arm)["relative"], residuals(ph, v, scara.arm)["relative"]
    assert v_ph <= v_ls, (v_ph, v_ls)  # seen 0.0529 against 0.0690


@pytest.mark.parametrize("robot", ["scara2", "ur5"])
def test_write_urdf_round_trip(tmp_path, robot, scara, scara_exact):
    """The identified inertials written into the URDF reload as the same dynamic parameters: the SCARA's
    physically consistent estimate, the UR5 (fixed tool links merged into the last bodies) with every body's
    mass, centre of mass and inertia perturbed physically."""
    import pinocchio as pin

    from flexarm.identify.writeback import write_urdf

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = scara.arm if robot == "scara2" else flexarm.load("ur5")
    if robot == "scara2":
        est = physical_ls(scara_exact, arm)
        pi = est.pi
    else:
        rng = np.random.default_rng(0)
        pi = np.concatenate([pin.Inertia(I.mass * (1 + 0.1 * rng.uniform(-1, 1)),
                                         I.lever + 0.01 * rng.uniform(-1, 1, 3),
                                         I.inertia * (1 + 0.1 * rng.uniform(-1, 1))).toDynamicParameters()
                             for I in list(arm.model.inertias)[1:]])
        est = pi
    path = write_urdf(arm, est, tmp_path / f"{robot}_identified.urdf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        back = flexarm.load(path, check_meshes=False)
    assert back.joint_names == arm.joint_names
    np.testing.assert_allclose(back.pi, pi, rtol=0, atol=1e-14 * np.abs(pi).max())
    ref = arm.with_dynamic_parameters(pi)
    rng = np.random.default_rng(1)
    for _ in range(3):
        q, v = rng.uniform(-2, 2, arm.n), rng.standard_normal(arm.n)
        np.testing.assert_allclose(back.M(q), ref.M(q), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(back.nle(q, v), ref.nle(q, v), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(back.base_parameters().project(back.pi), ref.base_parameters().project(pi),
                               rtol=1e-10, atol=1e-12)
    bad = pi.copy()
    bad[0] = -1.0
    with pytest.raises(ConfigError, match="not physically consistent"):
        write_urdf(arm, bad, tmp_path / "bad.urdf")


def test_body_inertial_is_the_parallel_axis_theorem():
    """write_urdf's conversion of a body's ten dynamic parameters to (c, I_c) equals Pinocchio's
    Inertia.FromDynamicParameters (the identify layer does not import Pinocchio itself)."""
    import pinocchio as pin

    from flexarm.identify.writeback import body_inertial

    pin.seed(3)
    for _ in range(20):
        inertia = pin.Inertia.Random()
        c, Ic = body_inertial(inertia.toDynamicParameters())
        assert np.allclose(c, inertia.lever, rtol=0, atol=1e-14)
        assert np.allclose(Ic, inertia.inertia, rtol=0, atol=1e-13 * max(1.0, np.abs(inertia.inertia).max()))
