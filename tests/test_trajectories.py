"""Tests of flexarm.trajectories: exact derivatives, boundary conditions, continuity, thesis figures.

Derivative checks compare each analytic derivative with the central finite difference of the next-lower
one, (D_k(t + h) - D_k(t - h)) / 2h with h = 1e-5 × (shortest polynomial piece), at times at least 3h away
from piece boundaries. Tolerance: 1e-6 × (1 + peak |D_{k+1}| over the trajectory). With a piece of
length T the truncation error h²/6·|D_{k+3}| is ~1e-10 (T²|D_{k+3}|/|D_{k+1}|) and the rounding error
~1e-16·|D_k|/h ~1e-11 (|D_k|/(T |D_{k+1}|)) of that scale, both far below it.
"""

from __future__ import annotations

import functools
import sysconfig
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexarm.errors import ConfigError
from flexarm.signals import Reference, ReferenceSample
from flexarm.trajectories import (
    DERIVATIVE_KEYS,
    SQUARE_CORNERS,
    CartesianMove,
    Jet,
    JointMove,
    SpeedPattern,
    cartesian_line,
    cartesian_square,
    planar_2r_fk,
    planar_2r_ik,
    rest_to_rest,
    smoothstep,
)
from flexarm.trajectories.jet import atan2, cos, sin, sqrt

FD_RTOL = 1e-6
EPS = 1e-9  # half-width of the interval used for left/right limits at a breakpoint [s]


@functools.cache
def peaks(ref) -> np.ndarray:
    """max |D_k| per joint over the trajectory, k = 0..4, shape (5, n) (cached per reference)."""
    return np.stack([ref.peak(k) for k in range(5)])


def assert_derivatives_match_fd(ref, ts):
    """Analytic derivative k+1 vs central FD of derivative k, k = 0..3 (tolerance: module docstring)."""
    ts = np.asarray(ts, dtype=float)
    joins = ref.breakpoints
    h = 1e-5 * np.min(np.diff(joins))
    ts = ts[np.min(np.abs(ts[:, None] - joins[None, :]), axis=1) > 3 * h]
    assert ts.size > 10
    centre, plus, minus = ref.sample(ts), ref.sample(ts + h), ref.sample(ts - h)
    for k in range(4):
        lo, hi = DERIVATIVE_KEYS[k], DERIVATIVE_KEYS[k + 1]
        fd = (plus[lo] - minus[lo]) / (2 * h)
        error = np.max(np.abs(fd - centre[hi]) / (1.0 + peaks(ref)[k + 1]), axis=0)
        assert np.all(error < FD_RTOL), f"{hi} vs FD of {lo}: relative error {error}"


def limits(ref, k, t) -> np.ndarray:
    """Left and right limits of D_k at t, shape (2, n) (evaluated at t ∓ EPS)."""
    return ref.sample([t - EPS, t + EPS])[DERIVATIVE_KEYS[k]]


def relative_jump(ref, k, t) -> float:
    """max over joints of |D_k(t + ε) - D_k(t - ε)| / (1 + peak |D_k|), ε = EPS.

    A continuous D_k changes by ~2ε|D_{k+1}|, at most ~1e-7 of its peak for these trajectories: below
    1e-6 counts as continuous, above 0.1 as a jump.
    """
    left, right = limits(ref, k, t)
    return float(np.max(np.abs(right - left) / (1.0 + peaks(ref)[k])))


def assert_at_rest(ref, t, q, up_to=4, rtol=1e-10):
    """q1d(t) = q and its derivatives 1..up_to are zero, to ``rtol`` × (1 + largest peak over the joints).

    Polynomial references meet 1e-10. The splines of CartesianMove meet their zero end derivatives only
    to the rounding of high B-spline derivatives, ~1e-7 (2e-4 rad/s⁴ against peaks of 1000 rad/s⁴).
    """
    s = ref(t)
    np.testing.assert_allclose(s.q, q, atol=1e-12)
    for k in range(1, up_to + 1):
        value = np.abs(s.derivative(k)) / (1.0 + peaks(ref)[k].max())
        assert np.all(value < rtol), f"{DERIVATIVE_KEYS[k]} at t={t}: {s.derivative(k)}"


# --------------------------------------------------------------------------------------------------
# smoothsteps and rest-to-rest polynomials


@pytest.mark.parametrize(
    ("order", "coef"),
    [
        (3, [0, 0, 3, -2]),
        (5, [0, 0, 0, 10, -15, 6]),
        (7, [0, 0, 0, 0, 35, -84, 70, -20]),
        (9, [0, 0, 0, 0, 0, 126, -420, 540, -315, 70]),
    ],
)
def test_smoothstep_coefficients(order, coef):
    np.testing.assert_allclose(smoothstep(order).coef, coef, atol=1e-11)


def test_septic_smoothstep_derivative_is_thesis_speed_pattern():
    tau = np.linspace(0, 1, 11)
    np.testing.assert_allclose(smoothstep(7).deriv()(tau), 140 * tau**3 * (1 - tau) ** 3, atol=1e-12)


PEAK_FACTOR = {5: 15 / 8, 7: 35 / 16, 9: 315 / 128}


@settings(max_examples=40, deadline=None)
@given(
    q0=st.lists(st.floats(-3, 3), min_size=1, max_size=4),
    delta=st.floats(0.05, 3),
    duration=st.floats(0.05, 5),
    order=st.sampled_from([5, 7, 9]),
)
def test_rest_to_rest_properties(q0, delta, duration, order):
    q0 = np.array(q0)
    q1 = q0 + delta * np.linspace(1, -1, q0.size)
    ref = rest_to_rest(q0, q1, duration, order=order)
    assert isinstance(ref, Reference) and ref.n == q0.size and ref.duration == pytest.approx(duration)
    m = (order - 1) // 2  # derivatives 1..m vanish at both ends
    assert_at_rest(ref, 0.0, q0, up_to=min(m, 4))
    assert_at_rest(ref, duration, q1, up_to=min(m, 4))
    mid = ref(duration / 2)
    np.testing.assert_allclose(mid.q, (q0 + q1) / 2, atol=1e-12)
    np.testing.assert_allclose(mid.dq, PEAK_FACTOR[order] * (q1 - q0) / duration, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ref.peak(1), PEAK_FACTOR[order] * np.abs(q1 - q0) / duration, rtol=1e-9)
    assert_at_rest(ref, -1.0, q0)  # held before the start ...
    assert_at_rest(ref, duration + 1.0, q1)  # ... and after the end
    assert_derivatives_match_fd(ref, np.linspace(0, duration, 37))


def test_reference_call_gives_sample():
    s = rest_to_rest(0.0, 1.0, 2.0)(0.5)
    assert isinstance(s, ReferenceSample) and s.t == 0.5 and s.x is None and s.q.shape == (1,)


def test_joint_move_waypoints_dwell_and_joins():
    waypoints = np.array([[0.0, 0.0], [1.0, -0.5], [0.2, 0.5], [0.2, 0.5]])
    ref = JointMove(waypoints, [1.0, 0.5, 0.3], dwell=[0.2, 0.1, 0.0, 0.4], order=9)
    assert ref.duration == pytest.approx(1.8 + 0.7)
    arrivals = [0.0, 1.2, 1.8, 2.1]  # time of arrival at each waypoint
    for w, t in zip(waypoints, arrivals, strict=True):
        assert_at_rest(ref, t, w)
    assert_at_rest(ref, 1.25, waypoints[1])  # during the dwell
    assert_at_rest(ref, 2.3, waypoints[3])  # identical waypoints: a rest
    for t in ref.breakpoints:  # nonic: continuous up to the snap at every join
        assert all(relative_jump(ref, k, t) < 1e-6 for k in range(5)), t
    assert_derivatives_match_fd(ref, np.linspace(0, ref.duration, 91))


def test_quintic_join_is_only_c2():
    ref = JointMove([[0.0], [1.0], [0.0]], 1.0, order=5)
    assert relative_jump(ref, 2, 1.0) < 1e-6
    # the jerk is 60Δ/T³ at both ends of a quintic: +60 arriving, -60 leaving back
    np.testing.assert_allclose(limits(ref, 3, 1.0)[:, 0], [60.0, -60.0], rtol=1e-6)


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: rest_to_rest(0.0, 1.0, -1.0), "duration"),
        (lambda: rest_to_rest([0.0, 1.0], [1.0], 1.0), "q1"),
        (lambda: rest_to_rest(0.0, np.nan, 1.0), "q1"),
        (lambda: rest_to_rest(0.0, 1.0, 1.0, order=6), "order"),
        (lambda: JointMove([[0.0]], [1.0]), "waypoints"),
        (lambda: JointMove([[0.0], [1.0]], [1.0, 2.0]), "durations"),
        (lambda: JointMove([[0.0], [1.0]], [0.0]), "durations"),
        (lambda: JointMove([[0.0], [1.0]], [1.0], dwell=-0.1), "dwell"),
        (lambda: rest_to_rest(0.0, 1.0, 1.0).sample([0.0, np.inf]), "ts"),
    ],
)
def test_polynomial_bad_arguments(call, argument):
    with pytest.raises(ConfigError, match=argument):
        call()


# --------------------------------------------------------------------------------------------------
# speed pattern of section 3.5


def test_speed_pattern_single_move():
    V, T0, Tc = 2.0, 0.08, 0.3
    ref = SpeedPattern(V, Tc, accel_time=T0, dwell=0.5, start=0.1)
    assert ref.n == 1 and ref.duration == pytest.approx(2 * T0 + Tc + 0.5)
    s = ref(T0)
    np.testing.assert_allclose(s.dq, V, rtol=1e-13)  # velocity exactly V after T0
    np.testing.assert_allclose(s.q - 0.1, V * T0 / 2, rtol=1e-12)  # displacement during acceleration
    for t in np.linspace(T0, T0 + Tc, 7):  # cruise at V
        np.testing.assert_allclose(ref(t).dq, V, rtol=1e-12)
        np.testing.assert_allclose(ref(t).ddq, 0.0, atol=1e-9)
    tau = np.linspace(0, 1, 13)
    acc = ref.sample(tau * T0)["ddq"][:, 0]
    np.testing.assert_allclose(acc, 140 * (V / T0) * tau**3 * (1 - tau) ** 3, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(ref.peak(2), 140 / 64 * V / T0, rtol=1e-9)  # at τ = 1/2
    end = 0.1 + V * (T0 + Tc)  # whole move
    assert_at_rest(ref, 0.0, [0.1])
    assert_at_rest(ref, 2 * T0 + Tc, [end])
    assert_at_rest(ref, ref.duration + 1.0, [end])
    for t in ref.breakpoints:  # C⁴: jerk and snap continuous everywhere, even at the phase changes
        assert all(relative_jump(ref, k, t) < 1e-6 for k in range(5)), t
    assert_derivatives_match_fd(ref, np.linspace(0, ref.duration, 101))


def test_speed_pattern_repetitions_back_and_forth_n_joints():
    V = np.array([1.0, -0.5, 0.0])
    ref = SpeedPattern(V, 0.2, dwell=0.1, repetitions=3, start=[0.0, 1.0, 2.0])
    assert ref.n == 3 and ref.duration == pytest.approx(3 * ref.move_time)
    reach = np.array([0.0, 1.0, 2.0]) + V * (0.08 + 0.2)
    np.testing.assert_allclose(ref(ref.move_time).q, reach, atol=1e-12)
    np.testing.assert_allclose(ref(2 * ref.move_time).q, [0.0, 1.0, 2.0], atol=1e-12)  # back again
    np.testing.assert_allclose(ref(ref.move_time + 0.08).dq, -V, rtol=1e-12)  # second move: -V
    np.testing.assert_allclose(ref(3 * ref.move_time).q, reach, atol=1e-12)
    assert_derivatives_match_fd(ref, np.linspace(0, ref.duration, 151))


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"velocity": 1.0, "cruise_time": -0.1}, "cruise_time"),
        ({"velocity": 1.0, "cruise_time": 0.1, "accel_time": 0.0}, "accel_time"),
        ({"velocity": [1.0, 2.0], "cruise_time": 0.1, "start": [0.0, 1.0, 2.0]}, "velocity"),
        ({"velocity": 1.0, "cruise_time": 0.1, "repetitions": 0}, "repetitions"),
        ({"velocity": 1.0, "cruise_time": 0.1, "dwell": np.inf}, "dwell"),
        ({"velocity": "fast", "cruise_time": 0.1}, "velocity"),
    ],
)
def test_speed_pattern_bad_arguments(kwargs, argument):
    with pytest.raises(ConfigError, match=argument):
        SpeedPattern(**kwargs)


# --------------------------------------------------------------------------------------------------
# jets


def test_jet_elementary_functions_exact():
    t0 = 0.7
    t = Jet.from_derivatives([t0, 1.0, 0.0, 0.0, 0.0])  # the identity function at t0
    s, c = np.sin(t0), np.cos(t0)
    np.testing.assert_allclose(sin(t).derivatives(), [s, c, -s, -c, s], rtol=1e-14)
    np.testing.assert_allclose(cos(t).derivatives(), [c, -s, -c, s, c], rtol=1e-14)
    np.testing.assert_allclose(
        sqrt(t).derivatives(),
        [t0**0.5, 0.5 * t0**-0.5, -0.25 * t0**-1.5, 0.375 * t0**-2.5, -0.9375 * t0**-3.5],
        rtol=1e-13,
    )
    np.testing.assert_allclose(
        (1.0 / t).derivatives(), [1 / t0, -(t0**-2), 2 * t0**-3, -6 * t0**-4, 24 * t0**-5], rtol=1e-13
    )
    np.testing.assert_allclose(atan2(sin(t), cos(t)).derivatives(), [t0, 1, 0, 0, 0], atol=1e-14)
    np.testing.assert_allclose(atan2(3 * t, 2.0 + 0 * t).derivatives()[1], 6 / (4 + 9 * t0**2), rtol=1e-14)
    np.testing.assert_allclose(((t * t - 1.0) / (t - 1.0)).derivatives(), [t0 + 1, 1, 0, 0, 0], atol=1e-11)


def test_planar_ik_fk_round_trip_on_jets():
    """FK(IK(p)) reproduces p and its four derivatives (checks IK, FK and all jet operations)."""
    rng = np.random.default_rng(0)
    p = rng.normal(size=(5, 50, 2))
    p[0] = rng.uniform(0.2, 0.45, size=(50, 2))
    x, y = Jet.from_derivatives(p[..., 0]), Jet.from_derivatives(p[..., 1])
    for elbow in (1, -1):
        q1, q2 = planar_2r_ik(x, y, elbow=elbow)
        assert np.all(np.sign(q2.c[0]) == elbow)
        xb, yb = planar_2r_fk(q1, q2)
        np.testing.assert_allclose(xb.derivatives(), p[..., 0], atol=1e-10)
        np.testing.assert_allclose(yb.derivatives(), p[..., 1], atol=1e-10)


# --------------------------------------------------------------------------------------------------
# the square of section 5.7

LITERAL, SMOOTH = cartesian_square("literal"), cartesian_square("smooth")


@pytest.fixture(params=["literal", "smooth"])
def square(request):
    return {"literal": LITERAL, "smooth": SMOOTH}[request.param]


def test_square_geometry_and_timing(square):
    corners = np.vstack([SQUARE_CORNERS, SQUARE_CORNERS[0]])
    assert square.duration == pytest.approx(1.6)  # 4 sides × (0.2 s accel + 0.2 s decel)
    rest_order = 2 if square is LITERAL else 4  # the literal jerk is not zero at the corners
    for k, c in enumerate(corners):  # the corners, at rest, every 0.4 s
        np.testing.assert_allclose(square(0.4 * k).x, [*c, 0.0], atol=1e-15)
        assert_at_rest(square, 0.4 * k, square(0.4 * k).q, up_to=rest_order)
    ts = np.linspace(0, 1.6, 16001)
    x = square.sample(ts)["x"]
    for k in range(4):  # each side: a straight line of 0.2 m, run in 0.4 s
        side = x[(ts >= 0.4 * k - 1e-12) & (ts <= 0.4 * (k + 1) + 1e-12)]
        np.testing.assert_allclose(side[[0, -1], :2], corners[[k, k + 1]], atol=1e-15)
        direction = (corners[k + 1] - corners[k]) / 0.2
        rel = side[:, :2] - corners[k]
        assert np.max(np.abs(rel - np.outer(rel @ direction, direction))) < 1e-15  # on the line
        assert np.all(np.diff(rel @ direction) >= 0)  # monotone: no overshoot at the corners
        np.testing.assert_allclose(np.sum(np.linalg.norm(np.diff(side, axis=0), axis=1)), 0.2, rtol=1e-12)
    speed = np.linalg.norm(np.diff(x, axis=0), axis=1) / np.diff(ts)
    assert speed.max() == pytest.approx(1.0, abs=1e-6)  # peak 1.0 m/s (chords of 1e-4 s: -O(dt²))
    mid_side = square.sample([0.2 - 1e-6, 0.2 + 1e-6])["x"]
    assert np.linalg.norm(mid_side[1] - mid_side[0]) / 2e-6 == pytest.approx(1.0, abs=1e-9)


def test_square_literal_profile_shape():
    """The 'fifth-order' acceleration segment comes out as s = L(τ³ - τ⁴/2)."""
    tau = np.linspace(0, 1, 9)
    along = LITERAL.sample(0.2 * tau)["x"][:, 1] - 0.2  # the first side runs along +y
    np.testing.assert_allclose(along, 0.2 * (tau**3 - tau**4 / 2), atol=1e-15)


def test_square_ik_reproduces_path(square):
    ts = np.random.default_rng(1).uniform(-0.1, 1.7, 2000)
    s = square.sample(ts)
    x, y = planar_2r_fk(s["q"][:, 0], s["q"][:, 1])
    np.testing.assert_allclose(np.stack([x, y], axis=1), s["x"][:, :2], atol=1e-9, rtol=0)
    assert np.all(s["x"][:, 2] == 0.0)


def test_square_derivatives_match_fd(square):
    assert_derivatives_match_fd(square, np.linspace(0, 1.6, 161) + 0.0013)


def test_square_literal_jerk_jumps_smooth_does_not():
    for t in (0.0, 0.4, 0.8, 1.2, 1.6):  # start, corners, end
        assert relative_jump(LITERAL, 2, t) < 1e-6  # acceleration continuous
        assert relative_jump(LITERAL, 3, t) > 0.1  # the jerk jumps
    np.testing.assert_allclose(limits(LITERAL, 3, 0.0)[0], 0.0)  # at rest before t = 0 ...
    assert np.max(np.abs(limits(LITERAL, 3, 0.0)[1])) > 250.0  # ... and a jerk of several 100 rad/s³ after
    assert relative_jump(LITERAL, 4, 0.2) > 0.1  # the literal snap also jumps at mid-side
    for t in SMOOTH.breakpoints:  # start, mid-sides, corners, end: continuous up to the snap
        assert all(relative_jump(SMOOTH, k, t) < 1e-6 for k in range(5)), t
    assert_at_rest(SMOOTH, 0.8, SMOOTH(0.8).q)


def test_square_joint_figures():
    """The figures reported in the docstring (the thesis quotes 2.44 and 4.71 rad/s: not reproduced)."""
    np.testing.assert_allclose(LITERAL.peak(1), [2.2825, 3.1606], atol=1e-3)
    np.testing.assert_allclose(SMOOTH.peak(1), [2.2845, 3.2232], atol=1e-3)
    np.testing.assert_allclose(LITERAL.peak(2), [18.96, 25.18], atol=0.02)
    np.testing.assert_allclose(SMOOTH.peak(2), [28.45, 37.33], atol=0.02)
    np.testing.assert_allclose(cartesian_square(elbow=-1).peak(1), LITERAL.peak(1), rtol=1e-6)
    fast = cartesian_square(accel_time=0.1)  # 0.2 s per side: the peak speed doubles to 2.0 m/s
    assert fast.duration == pytest.approx(0.8)
    np.testing.assert_allclose(fast.peak(1), 2 * LITERAL.peak(1), rtol=1e-4)


def test_square_laps_and_initial_rest():
    ref = cartesian_square("smooth", laps=2, initial_rest=0.3)
    assert ref.duration == pytest.approx(0.3 + 3.2)
    start = SMOOTH(0.0).q
    for t in (-1.0, 0.15, 0.3, 1.9, 3.5, 4.0):
        assert_at_rest(ref, t, start)
    np.testing.assert_allclose(ref(0.3 + 1.6 + 0.5).q, SMOOTH(0.5).q, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"profile": "fifth"}, "profile"),
        ({"accel_time": -0.2}, "accel_time"),
        ({"laps": 0}, "laps"),
        ({"initial_rest": -1.0}, "initial_rest"),
        ({"elbow": 0}, "elbow"),
        ({"l1": 0.0}, "l1"),
        ({"corners": [[0.2, 0.2, 0.0], [0.3, 0.3, 0.0]]}, "corners"),
        ({"corners": [[0.2, 0.2], [0.2, 0.2]]}, "corners"),
        ({"corners": [[0.2, 0.2], [0.8, 0.2]]}, "out of reach"),
        ({"corners": [[-0.3, 0.1], [-0.3, -0.1]]}, "negative x half-axis"),
    ],
)
def test_square_bad_arguments(kwargs, argument):
    with pytest.raises(ConfigError, match=argument):
        cartesian_square(**kwargs)


# --------------------------------------------------------------------------------------------------
# Cartesian lines for any arm (stand-in arms built from Pinocchio directly)

PANDA_URDF = (
    Path(sysconfig.get_paths()["purelib"])
    / "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
)
Q0_PANDA = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


class PinocchioArm:
    """Minimal stand-in for flexarm's arm: the kinematics interface CartesianMove uses."""

    def __init__(self, model: pin.Model, frame: str):
        self.model, self.data = model, model.createData()
        self.frame_id = model.getFrameId(frame)
        self.n = model.nv
        self.position_limits = (model.lowerPositionLimit.copy(), model.upperPositionLimit.copy())

    def frame_position(self, q, frame=None):
        assert frame is None
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.frame_id).translation.copy()

    def frame_jacobian(self, q, frame=None):
        assert frame is None
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED)


@pytest.fixture(scope="module")
def panda():
    model = pin.buildModelFromUrdf(str(PANDA_URDF))
    fingers = [model.getJointId(f"panda_finger_joint{i}") for i in (1, 2)]
    return PinocchioArm(pin.buildReducedModel(model, fingers, pin.neutral(model)), "panda_hand_tcp")


@pytest.fixture(scope="module")
def panda_move(panda):
    p0 = panda.frame_position(Q0_PANDA)
    waypoints = [p0 + np.array([0.0, 0.2, 0.0]), p0 + np.array([0.1, 0.2, -0.2])]
    return CartesianMove(panda, Q0_PANDA, waypoints, [0.6, 0.5], dwell=[0.1, 0.2, 0.1])


@pytest.fixture(scope="module")
def manipulator():
    return PinocchioArm(pin.buildSampleModelManipulator(), "effector_body")


def test_panda_cartesian_move_follows_lines(panda, panda_move):
    ref = panda_move
    assert ref.n == 7 and ref.duration == pytest.approx(1.5)
    assert ref.max_cartesian_error < 1e-9  # m; the default acceptance tolerance is 1e-6 m
    ts = np.random.default_rng(2).uniform(0, ref.duration, 300)
    s = ref.sample(ts)
    fk = np.array([panda.frame_position(q) for q in s["q"]])
    assert np.max(np.linalg.norm(fk - s["x"], axis=1)) < 1e-9
    p0 = panda.frame_position(Q0_PANDA)
    np.testing.assert_allclose(ref(0.1).x, p0, atol=1e-15)
    np.testing.assert_allclose(ref(0.4).x, p0 + np.array([0.0, 0.1, 0.0]), atol=1e-15)  # mid line 1
    np.testing.assert_allclose(ref(0.7).x, p0 + np.array([0.0, 0.2, 0.0]), atol=1e-15)
    np.testing.assert_allclose(ref(1.4).x, p0 + np.array([0.1, 0.2, -0.2]), atol=1e-15)
    assert_at_rest(ref, 0.0, Q0_PANDA)
    for t in (0.1, 0.7, 0.8, 0.9, 1.4, 1.5, 2.0):  # at rest at each waypoint, in the dwells, after the end
        assert_at_rest(ref, t, ref(t).q, rtol=1e-6)


def test_panda_cartesian_move_velocity_and_redundancy(panda, panda_move):
    """J(q) q̇ equals the path velocity; the redundancy stays resolved toward q0: (I - J⁺J)(q - q0) = 0."""
    ref = panda_move
    for t in np.linspace(0.12, 1.38, 15):
        s = ref(t)
        xdot = (ref(t + 1e-6).x - ref(t - 1e-6).x) / 2e-6
        jac = panda.frame_jacobian(s.q)[:3]
        np.testing.assert_allclose(jac @ s.dq, xdot, atol=1e-7)
        null = np.eye(7) - np.linalg.pinv(jac) @ jac
        assert np.linalg.norm(null @ (s.q - Q0_PANDA)) < 1e-7


def test_panda_cartesian_move_derivatives_match_fd(panda_move):
    assert_derivatives_match_fd(panda_move, np.linspace(0, panda_move.duration, 151) + 0.0017)
    for t in panda_move.breakpoints[::5]:  # spline knots (C⁸) and rests (C⁴ by the nonic time law)
        assert all(relative_jump(panda_move, k, t) < 1e-6 for k in range(5)), t


def test_sample_manipulator_line(manipulator):
    """A 6-joint arm (Pinocchio's sample manipulator), septic time law and spline."""
    q0 = np.array([0.3, 0.6, -1.2, 0.9, 0.5, 0.1])
    target = manipulator.frame_position(q0) + np.array([0.05, -0.05, 0.05])
    ref = cartesian_line(manipulator, q0, target, 0.5, order=7)
    assert ref.max_cartesian_error < 1e-9
    np.testing.assert_allclose(manipulator.frame_position(ref(0.5).q), target, atol=1e-12)
    assert_at_rest(ref, 0.5, ref(0.5).q, up_to=3, rtol=1e-6)
    assert_derivatives_match_fd(ref, np.linspace(0, 0.5, 51) + 0.0011)


def test_cartesian_move_refuses_singularity(manipulator):
    q0 = np.array([0.3, -0.6, 1.2, 0.2, 0.5, 0.1])  # this line drives joint 4 through 0 (arm stretched)
    target = manipulator.frame_position(q0) + np.array([0.05, -0.05, 0.05])
    message = r"singularity at t = 0\.\d+ s: singular value .* < min_singular_value = 0\.05"
    with pytest.raises(ConfigError, match=message):
        cartesian_line(manipulator, q0, target, 0.5, min_singular_value=0.05)


def test_cartesian_move_refusals(panda):
    p0 = panda.frame_position(Q0_PANDA)
    with pytest.raises(ConfigError, match="waypoints"):
        cartesian_line(panda, Q0_PANDA, [0.1, 0.2], 1.0)
    with pytest.raises(ConfigError, match="q0"):
        cartesian_line(panda, Q0_PANDA[:6], p0, 1.0)
    with pytest.raises(ConfigError, match="durations"):
        cartesian_line(panda, Q0_PANDA, p0 + 0.1, 0.0)
    with pytest.raises(ConfigError, match="q0 violates the position limits: joint 3"):
        cartesian_line(panda, np.zeros(7), p0, 1.0)
    with pytest.raises(ConfigError, match="t = "):  # 2 m away: out of reach (singular or no convergence)
        cartesian_line(panda, Q0_PANDA, p0 + np.array([2.0, 0.0, 0.0]), 1.0)
    narrow = PinocchioArm(panda.model, "panda_hand_tcp")
    narrow.position_limits = (Q0_PANDA - 0.05, Q0_PANDA + 0.05)
    with pytest.raises(ConfigError, match="violates the position limits"):
        cartesian_line(narrow, Q0_PANDA, p0 + np.array([0.0, 0.2, 0.0]), 1.0)


def test_reference_sample_shifted_is_the_taylor_expansion():
    """ReferenceSample.shifted(dt) (one (5, 5) Taylor map) equals the 4th-order expansion written out."""
    from flexarm.signals import ReferenceSample

    rng = np.random.default_rng(5)
    r = ReferenceSample(0.3, *(rng.normal(size=3) for _ in range(5)), np.ones(3))
    assert r.shifted(0.0) is r
    for dt in (1e-4, -1e-4, 0.02):
        s = r.shifted(dt)
        d = [dt**k / np.prod(range(1, k + 1)) for k in range(5)]
        want = [sum(d[j] * r.derivative(i + j) for j in range(5 - i)) for i in range(5)]
        for i in range(5):
            np.testing.assert_allclose(s.derivative(i), want[i], rtol=1e-15, atol=1e-15)
        assert s.t == pytest.approx(0.3 + dt) and s.x is r.x
