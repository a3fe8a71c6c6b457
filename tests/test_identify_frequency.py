"""flexarm.identify.frequency: Ks, Jm per joint from motor-side frequency responses only (issue #19).

Sensing of the simulated experiments (:func:`flexarm.identify.run_frequency_experiment` defaults): 1 kHz, motor
encoders of 2^17 counts per motor revolution through G_r (no link encoder), white noise on the measured motor
torque of 0.2 % of the URDF effort limit (4 / 2 N m on the SCARA, 0.3 / 0.056 N m on the UR5), multisine
torques of 2 % of the effort limit RMS added to PD + gravity, 3 periods of 1 s of which the first is discarded.
Stated tolerances: Ks and Jm within 2 % per joint (seen below 0.5 %).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.signal

import flexarm
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis, with_drives
from flexarm.identify import frequency as fq
from flexarm.identify.estimators import relative_errors

SCARA_POSES = [[0.3, 1.2], [-0.5, 2.2]]
UR5_POSES = [[0.0, -1.2, 1.5, -1.8, -1.57, 0.0], [1.0, -0.6, 1.0, -1.0, 1.0, 0.5]]


@pytest.fixture(scope="module")
def scara():
    return thesis.scara2()


@pytest.fixture(scope="module")
def ur5():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # with_drives: the URDF damping dropped, torque classes extrapolated
        return with_drives(flexarm.load("ur5"))


def _true(plant, q0, f, T):
    return fq.receptance(plant.arm.M(q0), plant.arm.gravity_derivative(q0), plant.stiffness, plant.rotor_inertia,
                         plant.motor_damping, plant.link_damping, f, T)


def test_receptance_is_the_zoh_model(scara):
    """The modal formula equals the zero-order-hold discretisation of the state-space model (scipy) and, without
    T, the continuous Z(s)⁻¹, Z = Jm s² + Dm s + Ks - Ks (M s² + D s + K_g + Ks)⁻¹ Ks."""
    q0 = np.array(SCARA_POSES[0])
    f = np.array([3.0, 21.0, 42.5, 120.0])
    M, Kg = scara.arm.M(q0), scara.arm.gravity_derivative(q0)
    Ks, Jm, Dm, D = (np.diag(x) for x in (scara.stiffness, scara.rotor_inertia, scara.motor_damping,
                                          scara.link_damping))
    n = 2
    Z0, I = np.zeros((n, n)), np.eye(n)
    Mi = np.linalg.inv(M)
    A = np.block([[Z0, I, Z0, Z0], [-Mi @ (Kg + Ks), -Mi @ D, Mi @ Ks, Z0], [Z0, Z0, Z0, I],
                  [np.linalg.solve(Jm, Ks), Z0, -np.linalg.solve(Jm, Ks), -np.linalg.solve(Jm, Dm)]])
    B = np.vstack([Z0, Z0, Z0, np.linalg.inv(Jm)])
    C = np.hstack([Z0, Z0, I, Z0])
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, C, np.zeros((n, n))), 1e-3, method="zoh")
    G = _true(scara, q0, f, 1e-3)
    for k, fk in enumerate(f):
        z = np.exp(2j * np.pi * fk * 1e-3)
        np.testing.assert_allclose(G[k], C @ np.linalg.solve(z * np.eye(4 * n) - Ad, Bd), rtol=1e-9, atol=1e-14)
        s = 2j * np.pi * fk
        Z = Jm * s**2 + Dm * s + Ks - Ks @ np.linalg.solve(M * s**2 + D * s + Kg + Ks, Ks)
        np.testing.assert_allclose(_true(scara, q0, [fk], None)[0], np.linalg.inv(Z), rtol=1e-9, atol=1e-14)


def _synthetic(plant, poses, seed=0):
    """Frequency responses of the exact linearised model (Q2 = G_d U at every line, no noise)."""
    rng = np.random.default_rng(seed)
    ms = fq.design_multisine(plant.n, amplitude=1.0, f_min=2.0, f_max=fq.default_band(plant, poses, 1e-3)[1])
    f = np.sort(np.concatenate([ms.frequencies(j) for j in range(plant.n)]))
    joint = np.concatenate([np.full(len(k), j) for j, k in enumerate(ms.lines)])[np.argsort(np.concatenate(ms.lines))]
    out = []
    for q0 in poses:
        U = 0.05 * (rng.standard_normal((len(f), plant.n)) + 1j * rng.standard_normal((len(f), plant.n)))
        U[np.arange(len(f)), joint] = 1.0  # the excited joint, the others a little feedback torque
        Q2 = np.einsum("lij,lj->li", _true(plant, np.asarray(q0), f, 1e-3), U)
        z = np.zeros((len(f), plant.n))
        out.append(fq.FrequencyResponse(np.asarray(q0, float), f, joint, U, Q2, z, z, 2, 1e-3))
    return out


@pytest.mark.parametrize("inertia", ["given", "fit"])
def test_fit_is_exact_on_model_responses(scara, inertia):
    """Noiseless responses of the model itself: Ks, Jm, Dm, D (and M(q0)) come back to 1e-6 from starting values
    30 % off (and, with inertia="fit", a prior link model with every inertial parameter 20 % off)."""
    resp = _synthetic(scara, SCARA_POSES)
    prior = scara.arm if inertia == "given" else scara.arm.with_dynamic_parameters(1.2 * scara.arm.pi)
    est = fq.frequency_fit(_fake(scara, len(resp)), prior, inertia=inertia, responses=resp,
                           start={"Jm": 1.3 * scara.rotor_inertia, "Ks": 0.7 * scara.stiffness})
    truth = {"stiffness": scara.stiffness, "rotor_inertia": scara.rotor_inertia,
             "motor_damping": scara.motor_damping, "link_damping": scara.link_damping}
    errs = {k: max(v) for k, v in relative_errors(est, truth).items()}
    assert max(errs.values()) < 1e-6, errs
    if inertia == "fit":
        for q0, M in zip(SCARA_POSES, est.settings["link_inertia"], strict=True):
            # the gravity stiffness stays the prior's: zero on the horizontal SCARA, so M is exact too
            np.testing.assert_allclose(M, scara.arm.M(q0), rtol=1e-6)


def _fake(plant, count):
    """Placeholder data sets (only their joint names are read when the responses are given)."""
    t = np.arange(4) * 1e-3
    z = np.zeros((4, plant.n))
    return [flexarm.identify.IdentificationData(t=t, q2=z, u=z, joint_names=plant.arm.joint_names)
            for _ in range(count)]


def test_scara_motor_side_only_within_tolerance(scara):
    """SCARA (Table 2.2), two poses, realistic sensing, the link inertia fitted from a prior 20 % off."""
    data = fq.run_frequency_experiment(scara, SCARA_POSES)
    assert all(not d.has("q1") and not d.has("v1") for d in data)  # motor side only
    prior = scara.arm.with_dynamic_parameters(1.2 * scara.arm.pi)
    est = fq.frequency_fit(data, prior, inertia="fit")
    err = relative_errors(est, data[0].meta["truth"])
    # stated: Ks, Jm within 2 % per joint (seen < 0.5 %); M_jj(q0), the link inertia seen, within 3 %
    assert max(err["stiffness"]) < 0.02 and max(err["rotor_inertia"]) < 0.02, err
    for q0, m in zip(SCARA_POSES, est.settings["link_inertia_seen"], strict=True):
        np.testing.assert_allclose(m, np.diag(scara.arm.M(q0)), rtol=0.03)
    assert 0.5 < est.settings["residual_rms"] < 2.0  # the fit is at the noise level
    assert np.all(est.group_std("stiffness") > 0)


def test_ur5_motor_side_only_within_tolerance(ur5):
    """UR5 with its catalog drives (6 joints, 104-167 Hz resonances), two poses, realistic sensing, the link
    inertia fitted from a prior with every inertial parameter 20 % off (taking that prior's M as known instead,
    inertia="given", gives Ks 5-17 % wrong: the docs' table)."""
    data = fq.run_frequency_experiment(ur5, UR5_POSES)
    est = fq.frequency_fit(data, ur5.arm.with_dynamic_parameters(1.2 * ur5.arm.pi), inertia="fit")
    err = relative_errors(est, data[0].meta["truth"])
    # stated: Ks, Jm within 2 % per joint (seen <= 0.69 %, <= 0.35 %); M_jj(q0) within 3 % (seen <= 1.9 %)
    assert max(err["stiffness"]) < 0.02 and max(err["rotor_inertia"]) < 0.02, err
    for q0, m in zip(UR5_POSES, est.settings["link_inertia_seen"], strict=True):
        np.testing.assert_allclose(m, np.diag(ur5.arm.M(q0)), rtol=0.03)


def test_cli_frequency_route_json(tmp_path, capsys):
    import json

    from flexarm.cli import main

    rc = main(["identify", "--robot", "scara2", "--route", "frequency", "--out", str(tmp_path), "--json",
               "--no-plots"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    rel = out["relative_error"]
    assert out["route"] == "frequency" and len(rel["stiffness"]) == len(rel["rotor_inertia"]) == 2
    assert max(rel["stiffness"]) < 0.02 and max(rel["rotor_inertia"]) < 0.02, rel
    folder = tmp_path / "identify_scara2_frequency"
    assert len(out["link_inertia_seen"]) == 2 and (folder / "report.json").is_file()
    # the written experiments (pose<k>.csv + pose<k>.frequency.json) identified as a real arm's logs
    logs = [str(folder / f"pose{k}.csv") for k in (1, 2)]
    assert all((folder / f"pose{k}.frequency.json").is_file() for k in (1, 2))
    rc = main(["identify", "--robot", "scara2", "--route", "frequency", "--data", logs[0], "--data", logs[1],
               "--out", str(tmp_path / "again"), "--json", "--no-plots"])
    assert rc == 0
    again = json.loads(capsys.readouterr().out)
    assert "relative_error" not in again  # a file carries no truth
    for g in ("stiffness", "rotor_inertia"):
        np.testing.assert_allclose(again["estimates"]["frequency"][g]["values"],
                                   out["estimates"]["frequency"][g]["values"], rtol=1e-4)  # solver tolerance
    # user errors: one line, exit 2
    (tmp_path / "lone.csv").write_text((folder / "pose1.csv").read_text())
    assert main(["identify", "--robot", "scara2", "--route", "frequency", "--data", str(tmp_path / "lone.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs its sidecar lone.frequency.json" in err[0]
    assert main(["identify", "--robot", "scara2", "--data", logs[0], "--data", logs[1]]) == 2
    assert "the time route identifies one log" in capsys.readouterr().err


def test_frequency_route_refuses_bad_input(scara):
    with pytest.raises(ConfigError, match="the band must satisfy"):
        fq.design_multisine(2, amplitude=1.0, f_min=10.0, f_max=600.0)
    with pytest.raises(ConfigError, match="whole number of samples"):
        fq.design_multisine(2, amplitude=1.0, f_min=1.0, f_max=100.0, period=1.0005)
    with pytest.raises(ConfigError, match="needs the multisine"):
        fq.frequency_response(_fake(scara, 1)[0])
    with pytest.raises(ConfigError, match="inertia must be"):
        fq.frequency_fit(_fake(scara, 1), scara.arm, inertia="guess")
    with pytest.raises(ConfigError, match="configurations must have shape"):
        fq.run_frequency_experiment(scara, [[0.0, 0.0, 0.0]])


def test_scara_ideal_sensing_default_poses(scara):
    """Ideal sensors and no torque noise on the default poses (seed 0): only the simulation's own departures from
    the linearised model (the quadratic velocity terms, the transient left after one period) remain, so Ks and
    Jm come back within 0.5 % (seen 0.05 %, 0.03 %; this case once went to a wrong minimum when the noiseless
    weights were relative per motor and line)."""
    from flexarm.identify.report import simulated_frequency_chain

    rep = simulated_frequency_chain(scara, exact=True)
    err = rep.relative_error
    assert max(err["stiffness"]) < 5e-3 and max(err["rotor_inertia"]) < 5e-3, err
    assert max(max(m) for m in err["link_inertia_seen"]) < 0.02, err["link_inertia_seen"]
