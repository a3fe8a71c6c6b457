"""The compiled chapter-5 kernels (flexarm.observers._native) against the Python reference path.

Bit-identical, asserted with ``np.array_equal`` throughout. The Python paths are written in the kernels'
order (no matrix-vector product: the Coriolis terms as zero-gravity RNEA velocity products, the squared
norms and V as numpy's pairwise sums, the RK4 instants' inputs and the reference's Taylor shift elementwise,
left to right), the kernels are compiled without FMA contraction and call the same Pinocchio algorithms
(ABA, RNEA, CRBA, the joint torque regressor). A tolerance would not do for the laws in any case: the
analytic θ̈d is a central difference of step 1e-4 s, which turns a round-off difference of θd into one 1e8
times larger.

Covered: the observer's update over recorded motions on the thesis SCARA and the 7-DOF panda (plain, the
robust term with ρ ≠ 0, the literal sgn, the torque filter), memory()/set_memory() and copies, and
closed-loop runs of the three laws of chapter 5 with their default constructions (``simulate``) compiled
vs ``native = False`` vs ``FLEXARM_NATIVE=0``. No timings (benchmarks/bench_laws.py).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from _cases import assert_same_run, mixed_arm
from flexarm.control import registry
from flexarm.errors import ConfigError
from flexarm.observers import RobustSlidingObserver, SlidingObserver, _native
from flexarm.sim import LowPass, simulate
from flexarm.sim.loop import measurement
from flexarm.trajectories import rest_to_rest

T = 0.001
LAWS = ("tracking_full_state", "tracking_observer", "tracking_adaptive")


def _set_native(law, flag):
    """Set ``native`` on a law and its observer (honoured from the next reset)."""
    law.native = flag
    if hasattr(law, "observer"):
        law.observer.native = flag
    return law


@pytest.fixture(scope="module")
def recordings(ch5_moves, sliding_kernels):
    """Per arm: the motor measurements and held torques of a closed-loop run of the observer law (Python path)."""
    out = {}
    for name, (plant, ref) in ch5_moves.items():
        law = _set_native(registry.get("tracking_observer").default(plant, sample_time=T, reference=ref), False)
        res = simulate(plant, law, ref, sample_time=T, duration=0.25)
        ys = [measurement(k * T, {s: res.y[s][k] for s in ("q2", "v2", "a2")}, "replay") for k in range(len(res.t))]
        held = np.vstack([np.zeros(plant.n), res.u[:-1]])  # u(k-1) at sample k
        out[name] = (plant, ys, held)
    return out


def _observers(plant, kind):
    if kind == "plain":
        cls, extra = SlidingObserver, {}
    elif kind == "robust":
        cls, extra = RobustSlidingObserver, {"rho": (0.5, 0.2, 0.3, 0.05)}
    elif kind == "sgn":
        cls, extra = SlidingObserver, {"layer_time": 0.0, "substeps": 3}
    else:
        cls, extra = SlidingObserver, {"torque_filter": LowPass(2, 0.4)}
    lam = 0.05 if plant.n > 2 else (0.01, 0.1)
    return [cls(plant, Q=30.0, lambda1=lam, gamma1=200.0, gamma2=100.0, sample_time=T, native=flag, **extra)
            for flag in (True, False)]


def _replay(obs, ys, held):
    out = []
    for k, (y, u) in enumerate(zip(ys, held, strict=True)):
        e = obs.update(k * T, y, u)
        out.append(np.concatenate([e.q1, e.v1, e.extra["q1c"], obs.memory()]))
    return np.array(out)


@pytest.mark.parametrize("kind", ["plain", "robust", "sgn", "filter"])
@pytest.mark.parametrize("arm", ["scara2", "panda"])
def test_observer_update_is_bit_identical(recordings, arm, kind):
    plant, ys, held = recordings[arm]
    fast, slow = _observers(plant, kind)
    a, b = _replay(fast, ys, held), _replay(slow, ys, held)
    assert fast._twin is not None and slow._twin is None
    assert np.all(np.isfinite(a))
    assert np.array_equal(a, b), f"max |diff| {np.abs(a - b).max():.3g}"
    assert fast.evaluations == slow.evaluations == 4 * fast.m * (len(ys) - 1)
    if kind == "robust":
        assert fast.last_zeta == slow.last_zeta > 0.0


def test_observer_rhs_kernel_matches(sliding_kernels, recordings):
    """One evaluation of (5.4.2) by the kernel (fso_rhs) equals SlidingObserver.rhs at random inputs."""
    plant, _, _ = recordings["panda"]
    obs, _ = _observers(plant, "robust")
    twin = _native.ObserverTwin(sliding_kernels, obs)
    twin.sync(obs.links)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x1, th, x1h, x2h = (rng.standard_normal(plant.n) for _ in range(4))
        th = plant.stiffness * (x1 + 1e-3 * th)
        d1, d2 = twin.rhs(x1, th, x1h, x2h)
        p1, p2 = obs.rhs(x1, th, x1h, x2h)
        assert np.array_equal(d1, p1) and np.array_equal(d2, p2)


def test_memory_rerun_and_copies_are_deterministic(recordings):
    """The sampled-data check perturbs memory() and reruns update: the compiled path keeps no state of its own;
    copies build their own twin."""
    plant, ys, held = recordings["panda"]
    fast, slow = _observers(plant, "robust")
    for k in range(40):
        fast.update(k * T, ys[k], held[k])
    z = fast.memory()
    rng = np.random.default_rng(0)
    for _ in range(3):
        zp = z + 1e-6 * rng.standard_normal(z.size)
        fast.set_memory(zp)
        slow.set_memory(zp)
        e1 = fast.update(40 * T, ys[40], held[40])
        fast.set_memory(zp)
        e2 = fast.update(40 * T, ys[40], held[40])
        e3 = slow.update(40 * T, ys[40], held[40])
        for e in (e2, e3):
            assert np.array_equal(e1.q1, e.q1) and np.array_equal(e1.v1, e.v1)
    fast.set_memory(z)
    for clone in (copy.copy(fast), copy.deepcopy(fast)):
        e = clone.update(40 * T, ys[40], held[40])
        fast.set_memory(z)
        ref = fast.update(40 * T, ys[40], held[40])
        assert clone._twin is not None and clone._twin is not fast._twin
        assert np.array_equal(e.q1, ref.q1) and np.array_equal(e.v1, ref.v1)


def test_parameters_follow_the_link_model(recordings):
    """set_parameters (an observer following P̂) reaches the compiled twin."""
    plant, ys, held = recordings["scara2"]
    fast, slow = _observers(plant, "robust")
    P = fast.links.nominal() * np.r_[np.full(fast.links.r, 1.2), np.full(plant.n, 0.8)]
    out = []
    for obs in (fast, slow):
        rows = []
        for k in range(60):
            if k == 30:
                obs.set_parameters(P)
            e = obs.update(k * T, ys[k], held[k])
            rows.append(np.concatenate([e.q1, e.v1]))
        out.append(np.array(rows))
    assert np.array_equal(out[0], out[1])
    assert not np.array_equal(out[0][35:], _replay(_observers(plant, "robust")[1], ys[:60], held[:60])[35:, :4])


@pytest.mark.parametrize("law_name", LAWS)
@pytest.mark.parametrize("arm", ["scara2", "panda"])
def test_closed_loop_runs_are_bit_identical(ch5_moves, sliding_kernels, monkeypatch, arm, law_name):
    plant, ref = ch5_moves[arm]
    spec = registry.get(law_name)
    duration = 0.3 if arm == "scara2" else 0.15

    def run(flag):
        law = _set_native(spec.default(plant, sample_time=T, reference=ref), flag)
        return law, simulate(plant, law, ref, sample_time=T, duration=duration)

    fast, a = run(True)
    slow, b = run(False)
    monkeypatch.setenv("FLEXARM_NATIVE", "0")
    off, c = run(True)
    assert fast._twin is not None and slow._twin is None and off._twin is None
    if hasattr(fast, "observer"):
        assert fast.observer._twin is not None and slow.observer._twin is None and off.observer._twin is None
        assert fast.observer.evaluations == slow.observer.evaluations > 0
    assert a.status == "ok"
    for other in (b, c):
        assert_same_run(a, other)


@pytest.mark.parametrize("arm", ["scara2", "panda", "mixed"])
def test_kernel_theta_derivatives_match(ch5_moves, sliding_kernels, arm):
    """θd, θ̇d, θ̈d, s, e, M̂ and Y_d of the law kernel equal the Python path at random states, with the
    adaptive law's estimate moved off the model's parameters; "mixed" has every joint type of the split
    Pinocchio passes (Y_d by the split Slotine-Li regressor, the Python path by two Pinocchio regressor calls)."""
    from flexarm.control.tracking import _STEPS

    if arm == "mixed":
        plant = mixed_arm()
        q0 = np.array([0.1, 0.3, -0.2, 0.4, 0.05, 0.02])
        ref = rest_to_rest(q0, q0 + 0.2, 1.0, order=9)
    else:
        plant, ref = ch5_moves[arm]
    law = _set_native(registry.get("tracking_adaptive").default(plant, sample_time=T, reference=ref), False)
    law.P_hat = law.P_hat * 1.1
    law.links.set(law.P_hat)
    twin = _native.LinksTwin(sliding_kernels, law.links, law.Ks, law.K1, law.K2, _STEPS)
    twin.sync(law.links)
    rng = np.random.default_rng(5)
    for k in range(10):
        r = ref(0.03 * k)
        q1, v1 = r.q + 0.01 * rng.standard_normal(plant.n), r.dq + 0.1 * rng.standard_normal(plant.n)
        q2, v2 = q1 + 1e-3 * rng.standard_normal(plant.n), v1 + 0.1 * rng.standard_normal(plant.n)
        got = twin.theta_derivatives(r, q1, v1, q2, v2, mass=True, regressor=True)
        th, dth, ddth, Y, s, e, M = law._theta_all(r, q1, v1, q2, v2, law.P_hat, mass=True)
        for x, y in zip(got, (th, dth, ddth, s, e, M, Y), strict=True):
            assert np.array_equal(x, y)
        np.testing.assert_allclose(Y @ law.P_hat + law.Ks * r.q - law.K2 * s, th, rtol=1e-10, atol=1e-9)


def test_split_dynamics_equal_pinocchio_on_every_joint_type(sliding_kernels):
    """The kernels run Pinocchio's ABA and RNEA split at the configuration (joint transforms and articulated
    inertias computed once per link position and shared by the evaluations there). On an arm with every
    1-DOF joint type the split covers (RZ, RY, RX, revolute about a tilted axis, prismatic along z and along a
    tilted axis, rotated joint origins) an evaluation of (5.4.2) equals SlidingObserver.rhs, which calls
    Pinocchio's own rnea/aba, bit for bit: at new positions, again at the same position with other
    velocities (the shared transforms, as RK4's stages 2 and 3 use them), and after new link parameters at
    the same position (the articulated inertias recomputed, the transforms kept)."""

    plant = mixed_arm()
    obs = RobustSlidingObserver(plant, Q=30.0, lambda1=0.05, gamma1=200.0, gamma2=100.0, sample_time=T,
                                rho=(0.5, 0.2, 0.3, 0.05))
    twin = _native.ObserverTwin(sliding_kernels, obs)
    twin.sync(obs.links)
    assert twin.split
    rng = np.random.default_rng(11)
    n = plant.n
    for k in range(12):
        x1 = 0.5 * rng.standard_normal(n)
        th = plant.stiffness * (x1 + 1e-3 * rng.standard_normal(n))
        for _ in range(2):  # twice at the same position (the shared transforms), other estimates
            x1h, x2h = x1 + 1e-3 * rng.standard_normal(n), rng.standard_normal(n)
            got, ref = twin.rhs(x1, th, x1h, x2h), obs.rhs(x1, th, x1h, x2h)
            assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1]), k
        if k % 3 == 2:  # new link parameters at the same position: the articulated inertias follow
            obs.links.set(obs.links.P * (1.0 + 0.05 * rng.random(obs.links.size)))
            twin.sync(obs.links)
            got, ref = twin.rhs(x1, th, x1h, x2h), obs.rhs(x1, th, x1h, x2h)
            assert np.array_equal(got[1], ref[1]), k
            # (and the parameters matter: the acceleration moved)
            obs.links.set(obs.links.nominal())
            twin.sync(obs.links)
            assert not np.array_equal(twin.rhs(x1, th, x1h, x2h)[1], got[1])


@pytest.mark.parametrize("law_name", LAWS)
def test_reset_builds_the_twins_before_the_first_sample(ch5_moves, sliding_kernels, law_name):
    """The compiled twins are decided and built at ``reset`` (a twin takes milliseconds to build, periods at 1 kHz),
    so the first compiled sample does not pay for them; ``native=False`` set before the reset leaves none, and a
    copy (which drops its twins) decides again at its first compiled sample."""
    import copy

    plant, ref = ch5_moves["panda"]
    law = registry.get(law_name).default(plant, sample_time=T, reference=ref)
    law.reset(0.0, None, ref)
    assert law._twin_decided and law._twin is not None
    if hasattr(law, "observer"):
        assert law.observer._twin_decided and law.observer._twin is not None
    other = copy.copy(law)
    assert not other._twin_decided and other._twin is None
    _set_native(law, False).reset(0.0, None, ref)
    assert law._twin is None and getattr(getattr(law, "observer", None), "_twin", None) is None


@pytest.mark.parametrize(("law_name", "fault"), [("tracking_observer", "sensor"), ("tracking_adaptive", "sensor"),
                                                 ("tracking_adaptive", "step")])
def test_a_non_finite_sample_ends_as_on_the_python_path(ch5_moves, sliding_kernels, law_name, fault):
    """A compiled sample does not check its inputs: on a non-finite torque it keeps nothing of the sample and runs
    it again on the Python path (Pinocchio's own calls). The compiled law then ends as the Python law does: the
    same error (type and message) at the same sample where the Python path names a non-finite input, else the
    same torques, NaN included (the loop's divergence check stops the run). Faults: a NaN motor acceleration at
    sample 60 (a sensor glitch; the observer law returns NaN, the adaptive law's Pinocchio call names q), and for
    the adaptive law a step gain Γ × 1e308 with the clip box opened (P̂ overflows within a few samples)."""
    plant, ref = ch5_moves["scara2"]
    res = simulate(plant, _set_native(registry.get(law_name).default(plant, sample_time=T, reference=ref), False),
                   ref, sample_time=T, duration=0.1)
    ys = [measurement(k * T, {s: res.y[s][k] for s in ("q2", "v2", "a2")}, "replay") for k in range(len(res.t))]
    if fault == "sensor":
        ys[60] = measurement(60 * T, {"q2": res.y["q2"][60], "v2": res.y["v2"][60], "a2": np.full(plant.n, np.nan)},
                             "replay")
    ends = []
    for flag in (True, False):
        law = _set_native(registry.get(law_name).default(plant, sample_time=T, reference=ref), flag)
        if fault == "step":
            law.gamma = law.gamma * 1e308
            law._c_lo, law._c_hi = np.full_like(law._c_lo, -np.inf), np.full_like(law._c_hi, np.inf)
        law.reset(0.0, ys[0], ref(0.0))
        assert (law._twin is not None) == flag
        us, error = [], None
        try:
            for k, y in enumerate(ys):
                us.append(law(k * T, y, ref(k * T)))
        except ConfigError as exc:
            error = (k, type(exc), str(exc))
        ends.append((np.array(us), error))
    (u_c, err_c), (u_py, err_py) = ends
    assert err_c == err_py
    assert np.array_equal(u_c, u_py, equal_nan=True)
    if law_name == "tracking_adaptive":
        assert err_py is not None and "must be finite" in err_py[2] and (err_py[0] == 60 or fault == "step")
    else:
        assert err_py is None and np.isnan(u_py[60]).all() and np.isfinite(u_py[:60]).all()


@pytest.mark.parametrize("law_name", ["tracking_observer", "tracking_adaptive"])
def test_a_copy_between_samples_owns_the_observer_state(ch5_moves, sliding_kernels, law_name):
    """A compiled sample keeps its results in one buffer of the twin and the observer's memory and estimate are
    views of it, advanced in place by the next sample: a copy of the observer taken between samples owns its own
    (``SlidingObserver.__getstate__`` copies them), so the law running on does not move it, and a copy of the law
    with that observer then runs on as the law did, bit for bit."""
    plant, ref = ch5_moves["scara2"]
    law = registry.get(law_name).default(plant, sample_time=T, reference=ref)
    res = simulate(plant, law, ref, sample_time=T, duration=0.06)
    ys = [measurement(k * T, {s: res.y[s][k] for s in ("q2", "v2", "a2")}, "replay") for k in range(len(res.t))]
    refs = [ref(k * T) for k in range(len(res.t))]
    law.reset(0.0, ys[0], refs[0])
    for k in range(30):
        law(k * T, ys[k], refs[k])
    assert law.observer._twin is not None
    obs = copy.copy(law.observer)
    kept = obs.memory().copy()
    other = copy.deepcopy(law)  # (the law's own state; its observer replaced by the shallow copy below)
    other.observer = obs
    rest = [law(k * T, ys[k], refs[k]) for k in range(30, len(ys))]
    np.testing.assert_array_equal(obs.memory(), kept)
    again = [other(k * T, ys[k], refs[k]) for k in range(30, len(ys))]
    assert np.array_equal(np.array(again), np.array(rest))
