"""Sensors (thesis 5.6-5.7): noise, bias, encoder quantisation, delay, the backward-difference motor
acceleration, the streaming Butterworth filter, motor-side noise, and bad specifications."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from flexarm import FlexibleJointArm, load
from flexarm.control import MotorPD
from flexarm.errors import ConfigError
from flexarm.sim import LowPass, Sensors, simulate
from flexarm.trajectories import cartesian_square

T = 0.002
N = 20_000


def run_chain(spec: Sensors, plant, q1, v1, q2, v2) -> dict[str, np.ndarray]:
    """Feed (K, n) true signals through a fresh chain; returns {signal: (K, n)} as delivered."""
    chain = spec.start(plant, T)
    out = [chain.measure(*(np.asarray(a[k], dtype=float) for a in (q1, v1, q2, v2))) for k in range(len(q1))]
    return {s: np.array([y[s] for y in out]) for s in ("q1", "v1", "q2", "v2", "a2")}


def smooth_signals(K: int = 400, n: int = 2, seed: int = 1):
    rng = np.random.default_rng(seed)
    t = np.arange(K) * T
    base = rng.uniform(0.5, 2.0, size=(4, 1, n))
    return [b * np.sin((i + 1) * 3.0 * t[:, None] + i) for i, b in enumerate(base)]


def test_white_noise_has_the_stated_std_and_is_reproducible(scara):
    std = np.array([0.1, 0.2])
    spec = Sensors(noise={"v2": std, "q1": 1e-3}, seed=7)
    zero = np.zeros((N, 2))
    y = run_chain(spec, scara, zero + 0.3, zero, zero - 0.2, zero + 1.0)
    e = y["v2"] - 1.0
    # std of the sample std is std/√(2N) = 0.5 %: 2.5 % is 5 of those
    np.testing.assert_allclose(e.std(axis=0), std, rtol=0.025)
    assert np.all(np.abs(e.mean(axis=0)) < 5 * std / np.sqrt(N))
    assert abs(np.corrcoef(e[1:, 0], e[:-1, 0])[0, 1]) < 5 / np.sqrt(N)  # white: no lag-1 correlation
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 5 / np.sqrt(N)  # independent per joint
    np.testing.assert_allclose((y["q1"] - 0.3).std(axis=0), 1e-3, rtol=0.025)
    # untouched signals are exact
    assert np.array_equal(y["q2"], zero - 0.2) and np.array_equal(y["v1"], zero)
    again = run_chain(spec, scara, zero + 0.3, zero, zero - 0.2, zero + 1.0)
    assert np.array_equal(again["v2"], y["v2"])
    other = run_chain(Sensors(noise={"v2": std, "q1": 1e-3}, seed=8), scara, zero + 0.3, zero, zero - 0.2,
                      zero + 1.0)
    assert not np.array_equal(other["v2"], y["v2"])


def test_bias_is_a_constant_offset(scara):
    q1, v1, q2, v2 = smooth_signals()
    y = run_chain(Sensors(bias={"q1": 0.01, "v2": [0.0, -0.5]}), scara, q1, v1, q2, v2)
    np.testing.assert_allclose(y["q1"] - q1, 0.01, rtol=0, atol=1e-15)
    np.testing.assert_allclose(y["v2"] - v2, np.broadcast_to([0.0, -0.5], v2.shape), rtol=0, atol=1e-15)
    assert np.array_equal(y["q2"], q2) and np.array_equal(y["v1"], v1)


def test_motor_encoder_quantises_q2_to_2pi_over_counts_times_gear_ratio(scara):
    counts = 4096
    step = 2 * np.pi / (counts * scara.gear_ratio)
    np.testing.assert_allclose(step, [2 * np.pi / (4096 * 100.135), 2 * np.pi / (4096 * 50.1775)])
    K = 3000
    q2 = np.c_[np.linspace(-0.3, 0.3, K), np.linspace(0.1, 0.13, K)] + 1e-7  # fine sweep over many steps
    z = np.zeros((K, 2))
    y = run_chain(Sensors(motor_encoder_counts=counts), scara, q2 + 0.05, z, q2, z)
    ticks = y["q2"] / step
    np.testing.assert_allclose(ticks, np.round(ticks), rtol=0, atol=1e-6)  # whole counts
    err = np.abs(y["q2"] - q2)
    assert np.all(err <= step / 2 * (1 + 1e-9))
    assert np.all(err.max(axis=0) > 0.45 * step)  # the error really spans the half step
    assert np.array_equal(y["q1"], q2 + 0.05)  # link side untouched


def test_link_encoder_quantises_q1(scara):
    counts = 2**14
    step = 2 * np.pi / counts
    K = 2000
    q1 = np.c_[np.linspace(0.0, 0.2, K), np.linspace(-1.0, -0.9, K)]
    z = np.zeros((K, 2))
    y = run_chain(Sensors(link_encoder_counts=counts), scara, q1, z, q1, z)
    np.testing.assert_allclose(y["q1"] / step, np.round(y["q1"] / step), rtol=0, atol=1e-9)
    assert np.abs(y["q1"] - q1).max() <= step / 2 * (1 + 1e-9)
    assert np.abs(y["q1"] - q1).max() > 0.45 * step
    assert np.array_equal(y["q2"], q1)


@pytest.mark.parametrize("d", [1, 3])
def test_delay_shifts_every_signal_by_whole_samples(scara, d):
    sig = smooth_signals()
    now = run_chain(Sensors(), scara, *sig)
    late = run_chain(Sensors(delay=d), scara, *sig)
    for s in ("q1", "v1", "q2", "v2", "a2"):
        assert np.array_equal(late[s][d:], now[s][:-d]), s
        assert np.array_equal(late[s][:d], np.repeat(now[s][:1], d, axis=0)), s  # held first sample


def test_a2_is_the_backward_difference_of_the_delivered_v2(scara):
    """(5.7): q̈_mc(k) = (q̇_m(k) - q̇_m(k-1)) / T of the *measured* (noisy, filtered) velocity."""
    sig = smooth_signals()
    spec = Sensors(noise={"v2": 0.1}, filters={"v2": LowPass(3, 0.3)}, delay=2, seed=3)
    y = run_chain(spec, scara, *sig)
    np.testing.assert_allclose(y["a2"][1:], np.diff(y["v2"], axis=0) / T, rtol=1e-12, atol=1e-9)
    assert np.array_equal(y["a2"][0], np.zeros(2))
    # without sensor errors it approximates the true acceleration of v2 = b sin(12 t + 3) with the half-sample
    # lag of a backward difference: relative error ~ ω T / 2 = 1.2 %
    clean = run_chain(Sensors(), scara, *sig)
    a_true = np.gradient(sig[3], T, axis=0)  # central difference: error (ω T)² / 6 ~ 1e-4
    err = np.abs(clean["a2"][2:] - a_true[2:]).max() / np.abs(a_true).max()
    assert 0.005 < err < 0.015


def test_streaming_butterworth_equals_offline_sosfilt(scara):
    rng = np.random.default_rng(11)
    K = 600
    v2 = np.cumsum(rng.standard_normal((K, 2)), axis=0) * 0.05 + rng.standard_normal((K, 2)) * 0.1
    z = np.zeros((K, 2))
    y = run_chain(Sensors(filters={"v2": LowPass(3, 0.3)}), scara, z, z, z, v2)
    sos = scipy.signal.butter(3, 0.3, output="sos")
    np.testing.assert_array_equal(LowPass(3, 0.3).sos(), sos)
    # initial condition: filter at rest at the first value (sosfilt_zi scaled by x[0])
    offline, _ = scipy.signal.sosfilt(sos, v2, axis=0, zi=scipy.signal.sosfilt_zi(sos)[:, :, None] * v2[0])
    np.testing.assert_allclose(y["v2"], offline, rtol=0, atol=1e-12 * np.abs(offline).max())
    assert np.abs(y["v2"] - v2).max() > 0.05  # it did filter
    # the filter is the one of 5.7: 3rd order, -3 dB at 0.3 Nyquist, unit DC gain
    _, h = scipy.signal.sosfreqz(sos, worN=[0.0, 0.3 * np.pi, np.pi])
    np.testing.assert_allclose(np.abs(h[:2]), [1.0, 1 / np.sqrt(2)], rtol=1e-9)
    assert np.abs(h[2]) < 1e-12
    # a2 is differentiated from the filtered v2 and then filtered by its own filter
    y2 = run_chain(Sensors(filters={"v2": LowPass(3, 0.3), "a2": LowPass(2, 0.5)}), scara, z, z, z, v2)
    raw_a2 = np.vstack([np.zeros((1, 2)), np.diff(y["v2"], axis=0) / T])
    sos2 = scipy.signal.butter(2, 0.5, output="sos")
    off2, _ = scipy.signal.sosfilt(sos2, raw_a2, axis=0, zi=scipy.signal.sosfilt_zi(sos2)[:, :, None] * raw_a2[0])
    np.testing.assert_allclose(y2["a2"], off2, rtol=0, atol=1e-12 * np.abs(off2).max())


def test_motor_side_noise_is_divided_by_the_gear_ratio(scara):
    zero = np.zeros((N, 2))
    y = run_chain(Sensors(noise={"v2": 0.1}, motor_side=True, seed=5), scara, zero, zero, zero, zero)
    np.testing.assert_allclose(y["v2"].std(axis=0), 0.1 / scara.gear_ratio, rtol=0.025)
    link = run_chain(Sensors(noise={"v2": 0.1}, seed=5), scara, zero, zero, zero, zero)
    np.testing.assert_allclose(link["v2"].std(axis=0), [0.1, 0.1], rtol=0.025)
    np.testing.assert_allclose(y["v2"] * scara.gear_ratio, link["v2"], rtol=1e-12)  # same draws, scaled


@pytest.mark.parametrize("make, match", [
    (lambda: Sensors(noise={"q3": 0.1}), r"noise names unknown signal 'q3'"),
    (lambda: Sensors(bias={"x": 0.1}), r"bias names unknown signal 'x'"),
    (lambda: Sensors(filters={"u": LowPass()}), r"filters names unknown signal 'u'"),
    (lambda: Sensors(noise={"v2": -0.1}), r"noise\['v2'\] must be finite and >= 0"),
    (lambda: Sensors(noise={"v2": [0.1, float("nan")]}), r"noise\['v2'\] must be finite and >= 0"),
    (lambda: Sensors(bias={"q1": float("inf")}), r"bias\['q1'\] must be finite"),
    (lambda: LowPass(3, 0.0), r"cutoff is a fraction of Nyquist in \(0, 1\)"),
    (lambda: LowPass(3, 1.0), r"cutoff is a fraction of Nyquist in \(0, 1\)"),
    (lambda: LowPass(3, 1.5), r"cutoff is a fraction of Nyquist in \(0, 1\)"),
    (lambda: LowPass(0, 0.3), r"order must be a positive integer"),
    (lambda: LowPass(2.5, 0.3), r"order must be a positive integer"),
    (lambda: Sensors(delay=-1), r"delay is a whole number of samples >= 0"),
    (lambda: Sensors(delay=1.5), r"delay is a whole number of samples >= 0"),
    (lambda: Sensors(motor_encoder_counts=0), r"motor_encoder_counts must be a positive integer"),
    (lambda: Sensors(link_encoder_counts=100.5), r"link_encoder_counts must be a positive integer"),
])
def test_bad_specs(make, match):
    with pytest.raises(ConfigError, match=match):
        make()


def test_specs_that_do_not_fit_the_plant(scara):
    with pytest.raises(ConfigError, match=r"noise\['v2'\] must be a scalar or \(2,\)"):
        Sensors(noise={"v2": [0.1, 0.1, 0.1]}).start(scara, T)
    with pytest.raises(ConfigError, match=r"bias\['q1'\] must be a scalar or \(2,\)"):
        Sensors(bias={"q1": np.zeros((2, 2))}).start(scara, T)
    no_gear = FlexibleJointArm(load("scara2"), stiffness=1e4, rotor_inertia=1.0)
    with pytest.raises(ConfigError, match=r"motor_encoder_counts needs the plant's gear_ratio"):
        Sensors(motor_encoder_counts=1000).start(no_gear, T)
    with pytest.raises(ConfigError, match=r"motor_side noise needs the plant's gear_ratio"):
        Sensors(noise={"v2": 0.1}, motor_side=True).start(no_gear, T)


def test_sensors_in_the_loop_are_seeded_and_logged(scara):
    """Through simulate: the logged y is what the sensors delivered, and runs are reproducible by seed."""
    ref = cartesian_square()
    spec = Sensors(noise={"v2": 0.1}, bias={"q2": 1e-3}, filters={"v2": LowPass()}, seed=2)
    a = simulate(scara, MotorPD(scara), ref, duration=0.2, sensors=spec)
    b = simulate(scara, MotorPD(scara), ref, duration=0.2, sensors=spec)
    c = simulate(scara, MotorPD(scara), ref, duration=0.2, sensors=Sensors(noise={"v2": 0.1}, bias={"q2": 1e-3},
                                                                        filters={"v2": LowPass()}, seed=3))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.y["v2"], b.y["v2"])
    assert not np.array_equal(a.y["v2"], c.y["v2"])
    np.testing.assert_allclose(a.y["q2"] - a.q2, 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(a.y["q1"], a.q1)
    np.testing.assert_allclose(a.y["a2"][1:], np.diff(a.y["v2"], axis=0) / T, rtol=1e-12, atol=1e-9)
    # the law acted on the delivered signals
    law = MotorPD(scara)
    u = law.kp_link * (a.ref["q"] - a.y["q2"]) + law.kv_link * (a.ref["dq"] - a.y["v2"])
    np.testing.assert_allclose(a.u, u, rtol=1e-13, atol=1e-12)
