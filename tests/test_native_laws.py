"""The compiled analytic steps of the chapter 3-4 laws (flexarm.control._native_laws, _laws.cpp) against the
Python path, which stays the reference: bitwise-identical torques, desired motor trajectories, estimates and
logs, on scara2 (thesis) and on the 7-DOF panda (a URDF arm), and the summation-order helpers of the
Python path (dot_rows, dot_cols, vdot, shift) against the formulas they replaced (BLAS products and
ReferenceSample.shifted) to round-off.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

import flexarm as fa
from _cases import library_or_skip, mixed_arm
from flexarm.control import _native_laws
from flexarm.control._common import dot_cols, dot_rows, link_jet, link_regressor, shift, vdot
from flexarm.control.adaptive import AdaptiveController
from flexarm.control.robust import RobustController
from flexarm.flexjoint import thesis, with_drives
from flexarm.signals import Measurement, ReferenceSample
from flexarm.trajectories import rest_to_rest

T = 0.001


def _panda():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDF damping notice
        return with_drives(fa.load("panda"))


ARMS = {
    "mixed": (mixed_arm, np.array([0.1, 0.3, -0.2, 0.4, 0.05, 0.02]), np.full(6, 0.2)),
    "scara2": (thesis.scara2, np.array([0.3, 0.9]), np.array([0.4, -0.5])),
    "panda": (_panda, np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8]), 0.3 * np.array([1, -1, 1, -1, 1, -1, 1.0])),
}


@pytest.fixture(scope="module", params=sorted(ARMS))
def case(request):
    make, q0, dq = ARMS[request.param]
    plant = make()
    ref = rest_to_rest(q0, q0 + dq, 1.0, order=9)
    return request.param, plant, ref


@pytest.fixture(scope="module")
def lib():
    return library_or_skip(_native_laws, "native law kernels")


def _states(plant, ref, count, seed=0):
    """(t, Measurement, ReferenceSample) near the reference: links and motors off it by a few mrad."""
    rng = np.random.default_rng(seed)
    n = plant.n
    out = []
    for k in range(count):
        t = 0.2 + k * T
        r = ref(t)
        q1 = r.q + 0.01 * rng.standard_normal(n)
        v1 = r.dq + 0.05 * rng.standard_normal(n)
        q2 = q1 + plant.arm.G(q1) / plant.stiffness + 1e-3 * rng.standard_normal(n)
        v2 = v1 + 0.05 * rng.standard_normal(n)
        out.append((t, Measurement(t, {"q1": q1, "v1": v1, "q2": q2, "v2": v2}), r))
    return out


def _run(law, samples):
    law.reset(samples[0][0], samples[0][1], samples[0][2])
    us, logs = [], []
    for t, y, r in samples:
        us.append(np.array(law(t, y, r)))
        logs.append({k: np.array(v) for k, v in law.internals().items()})
    return np.array(us), logs


def _same_logs(a, b):
    assert len(a) == len(b)
    for la, lb in zip(a, b, strict=True):
        assert la.keys() == lb.keys()
        for key in la:
            np.testing.assert_array_equal(la[key], lb[key], err_msg=key)


def test_kernel_regressor_and_jet_are_the_python_ones_bit_for_bit(case, lib):
    """The kernel's Slotine-Li link regressor (Pinocchio's joint torque regressor split at q: one set of joint
    transforms for both passes, only the base columns carried up the chain) and link jet equal the Python path's
    (two pinocchio.computeJointTorqueRegressor calls, pinocchio.aba) bit for bit; "mixed" has every joint
    type the split covers."""
    _, plant, _ = case
    k = _native_laws.kernel(plant, plant)
    rng = np.random.default_rng(1)
    n = plant.n
    for _ in range(5):
        q, v, a, vr, q2, v2 = (rng.standard_normal(n) for _ in range(6))
        Y = link_regressor(plant, q, v, a, vr)
        np.testing.assert_array_equal(k.link_regressor(q, v, a, vr), Y)
        a1, j1 = link_jet(plant, q, v, q2, v2)
        ka1, kj1 = k.link_jet(q, v, q2, v2, plant.stiffness, plant.link_damping)
        np.testing.assert_array_equal(ka1, a1)
        np.testing.assert_array_equal(kj1, j1)


@pytest.mark.parametrize("variant", ["default", "stiffness_eps"])
def test_adaptive_analytic_step_is_the_python_step_bit_for_bit(case, lib, variant):
    _, plant, ref = case
    if variant == "default":
        make = lambda native: AdaptiveController.default(plant, sample_time=T, reference=ref)  # noqa: E731
    else:  # K̂s adapted too (the q̇2d <-> dK̂s/dt loop), the ε term on, a mismatched jet model, V of a truth
        jet, truth = plant.perturbed(0.1, seed=3), plant.perturbed(0.05, seed=9)
        make = lambda native: AdaptiveController(  # noqa: E731
            plant, sample_time=T, unknown=("stiffness", "link", "motor"), adaptation_gain=0.5,
            lambda1=0.3, lambda2=2.0, derivatives="analytic", jet_model=jet, truth=truth, native=native)
    fast, slow = make(True), make(False)
    if variant == "default":
        slow.native = False
    assert fast._kernel() is not None and slow._kernel() is None
    samples = _states(plant, ref, 12)
    uf, lf = _run(fast, samples)
    us, ls = _run(slow, samples)
    np.testing.assert_array_equal(uf, us)
    _same_logs(lf, ls)
    np.testing.assert_array_equal(fast.p_hat, slow.p_hat)
    assert np.any(fast.p_hat != fast.p_init)  # the estimates moved: the rate was exercised


@pytest.mark.parametrize("variant", ["default", "all_bounds"])
def test_robust_analytic_step_is_the_python_step_bit_for_bit(case, lib, variant):
    _, plant, ref = case
    if variant == "default":
        fast = RobustController.default(plant, sample_time=T, reference=ref)
        slow = RobustController.default(plant, sample_time=T, reference=ref)
        slow.native = False
    else:  # bounds on every group (the implicit K̂s and U_p2, U_k2), a decaying layer, another fd step
        kw = dict(sample_time=T, relative_bounds={"link": 0.3, "stiffness": 0.5, "motor": 0.3}, gamma1=0.05,
                  gamma2=3.0, derivatives="analytic", jet_model=plant.perturbed(0.1, seed=4), fd_step=2e-4,
                  truth=plant.perturbed(0.05, seed=8))
        fast, slow = RobustController(plant, **kw), RobustController(plant, native=False, **kw)
    assert fast._kernel() is not None and slow._kernel() is None
    samples = _states(plant, ref, 8, seed=2)
    uf, lf = _run(fast, samples)
    us, ls = _run(slow, samples)
    np.testing.assert_array_equal(uf, us)
    _same_logs(lf, ls)
    assert np.any(lf[-1]["U_p1"] != 0)


def test_flexarm_native_0_forces_the_python_path(case, monkeypatch):
    _, plant, ref = case
    monkeypatch.setenv("FLEXARM_NATIVE", "0")
    law = AdaptiveController.default(plant, sample_time=T, reference=ref)
    assert law._kernel() is None
    assert RobustController.default(plant, sample_time=T, reference=ref)._kernel() is None
    from flexarm.control.hinf import FlexibleHinf

    assert FlexibleHinf.default(plant, sample_time=T, reference=ref)._kernel() is None


def test_ordered_sums_and_shift_equal_the_formulas_they_replace():
    """dot_rows/dot_cols/vdot (left-to-right sums) equal A @ x, A.T @ x, a @ b and shift equals ReferenceSample.shifted
    to 1e-12 relative to the sum of the magnitudes, on random data (only the rounding order differs)."""
    rng = np.random.default_rng(7)
    for m, k in ((2, 10), (7, 57), (1, 3)):
        A, x, y = rng.standard_normal((m, k)), rng.standard_normal(k), rng.standard_normal(m)
        np.testing.assert_allclose(dot_rows(A, x), A @ x, rtol=0, atol=1e-12 * (np.abs(A) @ np.abs(x)).max())
        np.testing.assert_allclose(dot_cols(A, y), A.T @ y, rtol=0, atol=1e-12 * (np.abs(A).T @ np.abs(y)).max())
        assert abs(vdot(x, x[::-1]) - x @ x[::-1]) <= 1e-12 * (np.abs(x) @ np.abs(x))
        rows = [rng.standard_normal(m) * 10.0**j for j in range(5)]
        r = ReferenceSample(0.3, *rows)
        for dt in (1e-4, -1e-4, 2e-3):
            s = r.shifted(dt)
            for got, want in zip(shift(r, dt), (s.q, s.dq, s.ddq), strict=True):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
        assert all(a is b for a, b in zip(shift(r, 0.0), (r.q, r.dq, r.ddq), strict=True))


@pytest.mark.parametrize("variant", ["default", "link_boundary", "link_sign"])
def test_flexible_hinf_step_is_the_python_step_bit_for_bit(case, lib, variant):
    from flexarm.control.hinf import FlexibleHinf

    _, plant, ref = case
    if variant == "default":  # (6.4.13), motor feedback, G0 also at the estimate
        fast = FlexibleHinf.default(plant, sample_time=T, reference=ref)
        slow = FlexibleHinf.default(plant, sample_time=T, reference=ref)
        slow.native = False
    else:  # (6.4.6) with robust terms on the drive parameters, G0 along the reference only
        base = FlexibleHinf.default(plant, sample_time=T, reference=ref)
        n = plant.n
        bounds = {"rotor_inertia": 0.2 * plant.rotor_inertia, "motor_damping": 0.3 * plant.motor_damping + 0.1,
                  "stiffness": 0.1 * plant.stiffness}
        kw = dict(kp=base.kp, feedback="link", bounds=bounds, robust=variant.split("_")[1],
                  boundary=np.full(n, 0.02))
        fast, slow = FlexibleHinf(plant, base.design, **kw), FlexibleHinf(plant, base.design, native=False, **kw)
    assert fast._kernel() is not None and slow._kernel() is None
    samples = _states(plant, ref, 8, seed=5)
    uf, lf = _run(fast, samples)
    us, ls = _run(slow, samples)
    np.testing.assert_array_equal(uf, us)
    _same_logs(lf, ls)
    if variant != "default":
        assert np.any(lf[-1]["t_robust"] != 0)


@pytest.mark.parametrize("law_name", ["h2_rigid", "hinf_rigid", "hinf_rigid_reference", "rigid_arm"])
def test_rigid_hinf_step_is_the_python_step_bit_for_bit(case, lib, law_name):
    from flexarm.control.hinf import RigidH2, RigidHinf

    _, plant, ref = case
    if law_name == "h2_rigid":
        fast, slow = (RigidH2.default(plant, sample_time=T, reference=ref) for _ in range(2))
    elif law_name == "rigid_arm":  # a RigidArm model (no J_add), M, C, G along the reference (6.3.12)
        base = RigidHinf.default(plant.arm, sample_time=T, reference=ref)
        fast, slow = (RigidHinf(plant.arm, base.design, evaluate_at="reference", native=nat) for nat in (True, False))
    else:
        fast, slow = (RigidHinf.default(plant, sample_time=T, reference=ref) for _ in range(2))
        if law_name == "hinf_rigid_reference":
            fast.evaluate_at = slow.evaluate_at = "reference"
    slow.native = False
    assert fast._kernel() is not None and slow._kernel() is None
    samples = _states(plant, ref, 8, seed=6)
    uf, lf = _run(fast, samples)
    us, ls = _run(slow, samples)
    np.testing.assert_array_equal(uf, us)
    _same_logs(lf, ls)


def test_a_non_finite_input_is_reported_as_on_the_python_path(case, lib):
    """The compiled steps do not check their inputs: a NaN state gives a non-finite torque, and the law redoes
    the sample on its Python path, which raises the NonFiniteError naming the argument and the joint."""
    from flexarm.control.hinf import FlexibleHinf, RigidHinf
    from flexarm.errors import NonFiniteError

    _, plant, ref = case
    t, y, r = _states(plant, ref, 1)[0]
    bad = dict(y.values)
    bad["q1"] = bad["q1"].copy()
    bad["q1"][0] = np.nan
    bad["q2"] = bad["q2"].copy()
    bad["q2"][0] = np.nan
    y_bad = Measurement(t, bad)
    for law in (AdaptiveController.default(plant, sample_time=T, reference=ref),
                RobustController.default(plant, sample_time=T, reference=ref),
                FlexibleHinf.default(plant, sample_time=T, reference=ref),
                RigidHinf.default(plant, sample_time=T, reference=ref)):
        law.reset(t, y, r)
        assert law._kernel() is not None
        with pytest.raises(NonFiniteError, match="must be finite"):
            law(t, y_bad, r)


def test_two_pass_slotine_li_regressor_equals_the_three_pass_one(case):
    """_common.link_regressor (Y(q, w, a) - Y0(q, z), w, z = (v ± v_r)/2, gravity off in Y0) equals
    FlexibleJointArm.link_regressor (RigidArm.regressor's Y(q, 0, a) + ¼[Y(q, v + v_r, 0) - Y(q, v - v_r, 0)]) to
    1e-12 of the largest entry on random states, and Y0 π = C(q, v) v."""
    _, plant, _ = case
    arm, rng = plant.arm, np.random.default_rng(11)
    for _ in range(10):
        q, v, a, vr = arm.random_configuration(rng), *(rng.standard_normal(plant.n) for _ in range(3))
        new, old = link_regressor(plant, q, v, a, vr), plant.link_regressor(q, v, a, vr)
        np.testing.assert_allclose(new, old, rtol=0, atol=1e-12 * np.abs(old).max())
        cv = arm.C(q, v) @ v
        np.testing.assert_allclose(arm.velocity_regressor(q, v) @ arm.pi, cv, rtol=0,
                                   atol=1e-12 * max(np.abs(cv).max(), 1.0))


def test_copies_share_no_stale_constants_and_pickles_drop_the_kernel(case, lib):
    """frozen() (a copy with zero gains) and the law alternate, each on its own frame (the copy makes its own at its
    first call): both stay the Python path's; a law restored from its pickling state finds its kernel again."""
    _, plant, ref = case
    fast = AdaptiveController.default(plant, sample_time=T, reference=ref)
    slow = AdaptiveController.default(plant, sample_time=T, reference=ref)
    slow.native = False
    samples = _states(plant, ref, 6, seed=12)
    for law in (fast, slow):
        law.reset(samples[0][0], samples[0][1], samples[0][2])
        law(*samples[0])
    fast_frozen, slow_frozen = fast.frozen(), slow.frozen()
    for law in (fast_frozen, slow_frozen):
        law.reset(samples[1][0], samples[1][1], samples[1][2])
    for t, y, r in samples[1:]:
        for a, b in ((fast, slow), (fast_frozen, slow_frozen)):
            np.testing.assert_array_equal(a(t, y, r), b(t, y, r))
    np.testing.assert_array_equal(fast_frozen.p_hat, fast_frozen.p_init)
    state = fast.__getstate__()  # what pickle and deepcopy take: no kernel handle, no addresses
    assert "_compiled" not in state and "_frames" not in state and "_compiled" in fast.__dict__
    again = object.__new__(AdaptiveController)
    again.__dict__.update(state)
    t, y, r = samples[-1]
    np.testing.assert_array_equal(again(t + T, y, r), slow(t + T, y, r))
    assert again._kernel() is not None


@pytest.mark.parametrize("law_cls", [AdaptiveController, RobustController])
def test_the_reordered_path_equals_the_old_formulas(case, law_cls, monkeypatch):
    """The laws with the old formulas (three-pass regressor, BLAS products, ReferenceSample.shifted) against the
    current path (compiled or not: bitwise the same) on states near the reference: u to 1e-12 of max|u|, q̈2d
    to 1e-10 of its largest entry (the central second difference amplifies the reordering's round-off by
    1/h²; measured: u 2-6e-14, q̈2d 3e-14..1.3e-12)."""
    import flexarm.control.adaptive as adaptive_mod
    import flexarm.control.robust as robust_mod

    _, plant, ref = case
    samples = _states(plant, ref, 10, seed=13)
    new = law_cls.default(plant, sample_time=T, reference=ref)
    u_new, logs_new = _run(new, samples)
    mod = adaptive_mod if law_cls is AdaptiveController else robust_mod
    monkeypatch.setattr(mod, "link_regressor", lambda model, q, v, a, vr: model.link_regressor(q, v, a, vr))
    monkeypatch.setattr(mod, "dot_rows", lambda A, x: A @ x)
    monkeypatch.setattr(mod, "dot_cols", lambda A, x: A.T @ x)
    monkeypatch.setattr(mod, "shift", lambda r, dt: tuple(r.shifted(dt)[1:4]))
    monkeypatch.setattr(mod, "vdot", lambda a, b: float(a @ b))
    old = law_cls.default(plant, sample_time=T, reference=ref)
    old.native = False
    u_old, logs_old = _run(old, samples)
    np.testing.assert_allclose(u_new, u_old, rtol=0, atol=1e-12 * np.abs(u_old).max())
    dd_new, dd_old = (np.array([lg["ddq2d"] for lg in logs]) for logs in (logs_new, logs_old))
    np.testing.assert_allclose(dd_new, dd_old, rtol=0, atol=1e-10 * np.abs(dd_old).max())


@pytest.mark.parametrize("law_cls", [AdaptiveController, RobustController])
def test_each_law_keeps_its_own_outputs(case, lib, law_cls):
    """A compiled step writes into its law's own frame and the law's logs are views of it (valid until the law's
    next call; the simulator copies them at once): a copy makes its own frame at its first call, so two laws
    alternating on different states keep their own torques and logs, which equal the Python path's."""
    _, plant, ref = case
    law = law_cls.default(plant, sample_time=T, reference=ref)
    other, slow = copy.copy(law), copy.copy(law)
    slow.native = False
    mine, theirs = _states(plant, ref, 5, seed=21), _states(plant, ref, 5, seed=22)
    for each, samples in ((law, mine), (other, theirs), (slow, mine)):
        each.reset(samples[0][0], samples[0][1], samples[0][2])
    for (t, y, r), (_, y_other, _) in zip(mine, theirs, strict=True):
        u = law(t, y, r)
        logged = {k: np.array(v) for k, v in law.internals().items()}
        u_other = other(t, y_other, r)
        assert not np.array_equal(u, u_other)
        np.testing.assert_array_equal(u, slow(t, y, r))  # unchanged by the other law's call
        _same_logs([{k: np.array(v) for k, v in law.internals().items()}], [logged])
        _same_logs([logged], [{k: np.array(v) for k, v in slow.internals().items()}])
    assert law._frames[1] is not other._frames[1]
