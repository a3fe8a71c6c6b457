"""Compiled law kernels (Law.compiled -> flexarm.protocols.CompiledLaw) run inside the compiled plant loop.

The Python ``__call__`` of every stock law stays the definition: the kernel does the same operations in
the same order, so a whole rollout in C equals the Python law sample by sample bit for bit (states,
torques, divergence reports), alone and in ``simulate_batch``. A subclass of a stock law runs its own
Python (``compiled()`` is None for it), which is how these tests get the Python path of the same law.
"""

from __future__ import annotations

import numpy as np
import pytest

import flexarm as fa
from flexarm.analysis import checked_law
from flexarm.control import MotorPD, PDGravity, RigidComputedTorque
from flexarm.control.hinf import FlexibleHinf, RigidHinf
from flexarm.flexjoint import thesis, with_drives
from flexarm.sim import ClosedLoop, Sensors, simulate, simulate_batch
from flexarm.sim.kernel import CHUNK, Kernel, compiled_law, sample_grid
from flexarm.sim.loop import measurement
from flexarm.trajectories import rest_to_rest


def _python_twin(law):
    """The same law object as an instance of a subclass: its Python __call__, no compiled kernel."""
    sub = type(f"Python{type(law).__name__}", (type(law),), {})
    twin = sub.__new__(sub)
    twin.__dict__.update(law.__dict__)
    assert twin.compiled() is None
    return twin


@pytest.fixture(scope="module")
def arms():
    """(label, plant, reference) on scara2, the 7-DOF panda and the 6-DOF UR5 with catalogue drives."""
    import warnings

    out = []
    scara = thesis.scara2()
    q0 = np.array([0.3, 0.9])
    out.append(("scara2", scara, rest_to_rest(q0, q0 + np.array([0.4, -0.5]), 1.2, order=9)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDF damping notice of with_drives
        for name, q0 in (("panda", np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8])),
                         ("ur5", np.array([0.2, -1.2, 1.4, -1.5, -1.5, 0.3]))):
            plant = with_drives(fa.load(name))
            out.append((name, plant, rest_to_rest(q0, q0 + 0.3, 1.2, order=9)))
    return out


def _laws(plant, ref, T):
    specs = fa.control.registry
    yield "pd", specs.get("pd").default(plant, sample_time=T, reference=ref)
    yield "pd_gravity", specs.get("pd_gravity").default(plant, sample_time=T, reference=ref)
    ct = specs.get("computed_torque").default(plant, sample_time=T, reference=ref)
    yield "computed_torque", ct
    yield "computed_torque(link)", RigidComputedTorque(plant, kp=ct.kp, kv=ct.kv, feedback="link")
    yield "h2_rigid", specs.get("h2_rigid").default(plant, sample_time=T, reference=ref)
    hinf = specs.get("hinf_rigid").default(plant, sample_time=T, reference=ref)
    yield "hinf_rigid", hinf
    # (6.3.12) as printed, M0, C0, G0 along the reference: it need not hold with the default's gains
    yield "hinf_rigid(reference)", RigidHinf(plant, hinf.design, evaluate_at="reference")
    flexible, _ = checked_law("hinf_flexible", plant, sample_time=T, reference=ref)  # (the panda's is retuned)
    yield "hinf_flexible", flexible
    bounds = {"rotor_inertia": 0.1 * plant.rotor_inertia, "motor_damping": 0.1 * plant.motor_damping,
              "stiffness": 0.1 * plant.stiffness}
    for robust in ("sign", "boundary"):  # (6.4.6) with the robust terms, on the motor design's gains
        yield f"hinf_flexible({robust}, link)", FlexibleHinf(plant, flexible.design, kp=flexible.kp, feedback="link",
                                                             bounds=bounds, robust=robust)


def _same(a, b):
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.ee, b.ee)
    assert a.meta["status"] == b.meta["status"] and a.meta.get("divergence") == b.meta.get("divergence")
    assert a.internals.keys() == b.internals.keys()  # what the law logs (the chapter-6 laws' s), NaN rows too
    for key in a.internals:
        np.testing.assert_array_equal(a.internals[key], b.internals[key], err_msg=key)


def test_every_stock_law_offers_a_kernel_its_subclasses_do_not(arms):
    _, plant, ref = arms[1]
    for name, law in _laws(plant, ref, 1e-3):
        kernel = law.compiled()
        assert kernel is not None and kernel.kernel in ("motor_pd", "pd_gravity", "computed_torque",
                                                        "rigid_hinf", "flexible_hinf"), name
        assert all(np.shape(g) == (plant.n,) for g in kernel.gains)
        assert all(np.shape(m) == (plant.n, plant.n) for m in kernel.matrices)
        assert _python_twin(law).compiled() is None
        if isinstance(law, RigidHinf):  # logs s = ė + K e, as the Python law; native=False: the Python law
            assert kernel.logs == ("s",) and kernel.options == (int(law.evaluate_at == "measured"),)
            assert RigidHinf(plant, law.design, native=False).compiled() is None
        if isinstance(law, FlexibleHinf):
            assert kernel.logs == ("q2d", "s_m", "t_robust")
            assert FlexibleHinf(plant, law.design, kp=law.kp, native=False).compiled() is None


def test_a_compiled_rollout_equals_the_python_law_bit_for_bit(lib, arms):
    """1.2 s at 1 kHz (1201 samples: more than one compiled stretch of CHUNK samples) on three arms."""
    T = 1e-3
    for label, plant, ref in arms:
        assert sample_grid(ref, None, T).N > CHUNK
        for name, law in _laws(plant, ref, T):
            loop = ClosedLoop(plant, law, ref, sample_time=T, sensors=Sensors())
            assert compiled_law(loop) is not None, (label, name)  # the compiled path is the one taken
            fast = simulate(plant, law, ref, sample_time=T, on_divergence="return")
            slow = simulate(plant, _python_twin(law), ref, sample_time=T, on_divergence="return")
            # the registered defaults hold; link feedback through the spring with the motor design's gains
            # need not (it diverges on scara2: the same sample in both paths), nor the H∞ law along the reference
            assert fast.meta["status"] == "ok" or name.endswith(("link)", "(reference)")), (label, name)
            _same(fast, slow)
            if isinstance(law, RigidHinf) and fast.meta["status"] == "ok":  # the logged s is the law's
                r = ref(fast.t[-1])
                s_end = fast.y["v1"][-1] - r.dq + law.link.K @ (fast.y["q1"][-1] - r.q)
                np.testing.assert_allclose(fast.internals["s"][-1], s_end, rtol=1e-12, atol=1e-12)


def test_the_rewritten_python_laws_equal_their_textbook_forms(arms):
    """PD + gravity sums ∂G/∂q q̇1d left to right and computed torque uses RNEA(q, v, a) + Jm a instead of
    (M + Jm) a + C v + G: the same law up to the rounding of a different summation order."""
    rng = np.random.default_rng(3)
    for _, plant, ref in arms:
        arm, n = plant.arm, plant.n
        pdg = PDGravity(plant, kp=rng.uniform(50, 500, n), kv=rng.uniform(1, 20, n))
        ct = RigidComputedTorque(plant, kp=rng.uniform(50, 500, n), kv=rng.uniform(5, 40, n))
        for t in np.linspace(0.0, ref.duration, 7):
            r = ref(t)
            q2, v2 = r.q + rng.normal(0, 0.05, n), r.dq + rng.normal(0, 0.2, n)
            y = measurement(t, {"q2": q2, "v2": v2}, "test")
            q2d = r.q + arm.G(r.q) / plant.stiffness
            dq2d = r.dq + arm.gravity_derivative(r.q) @ r.dq / plant.stiffness
            textbook = pdg.kp * (q2d - q2) + pdg.kv * (dq2d - v2) + arm.G(r.q)
            np.testing.assert_allclose(pdg(t, y, r), textbook, rtol=1e-12, atol=1e-12 * np.abs(textbook).max())
            a = r.ddq - ct.kv * (v2 - r.dq) - ct.kp * (q2 - r.q)
            textbook = (arm.M(q2) + np.diag(plant.rotor_inertia)) @ a + arm.nle(q2, v2) \
                + (plant.link_damping + plant.motor_damping) * v2
            np.testing.assert_allclose(ct(t, y, r), textbook, rtol=1e-12, atol=1e-11 * np.abs(textbook).max())


def test_a_diverging_compiled_rollout_reports_what_the_python_one_does(lib, arms):
    """Gains far beyond the sampling limit: the run blows up; both paths stop at the same sample with the
    same divergence record and the same partial result."""
    _, plant, ref = arms[1]
    law = MotorPD(plant, kp=np.full(plant.n, 2e5), kv=np.full(plant.n, 2e3)) if plant.gear_ratio is not None \
        else PDGravity(plant, kp=np.full(plant.n, 2e5 * 100), kv=np.full(plant.n, 2e3 * 100))
    fast = simulate(plant, law, ref, sample_time=1e-3, on_divergence="return")
    slow = simulate(plant, _python_twin(law), ref, sample_time=1e-3, on_divergence="return")
    assert fast.meta["status"] == "diverged" and len(fast.t) < 1201
    _same(fast, slow)


def test_the_compiled_kernel_is_used_only_where_it_is_the_same_law(lib, arms):
    """A law built on another model than the plant (its G / RNEA would differ), an observer, non-ideal
    sensors or a torque limit: the Python law runs (and gives what it always gave)."""
    _, plant, ref = arms[0]
    T = 1e-3
    other = plant.perturbed(0.1, seed=1)
    law = PDGravity(other, kp=100.0 * plant.gear_ratio, kv=2.0 * plant.gear_ratio)
    assert law.compiled() is not None
    assert compiled_law(ClosedLoop(plant, law, ref, sample_time=T, sensors=Sensors())) is None
    _same(simulate(plant, law, ref, sample_time=T, duration=0.3),
          simulate(plant, _python_twin(law), ref, sample_time=T, duration=0.3))
    mine = PDGravity(plant, kp=100.0 * plant.gear_ratio, kv=2.0 * plant.gear_ratio)
    assert compiled_law(ClosedLoop(plant, mine, ref, sample_time=T, sensors=Sensors())) is not None
    for extra in ({"sensors": Sensors(delay=1)}, {"torque_limit": 50.0}):
        loop = ClosedLoop(plant, mine, ref, sample_time=T, **({"sensors": Sensors()} | extra))
        assert compiled_law(loop) is None, extra
    assert MotorPD(plant).compiled().model is None  # no rigid-body terms: any plant


def test_a_batch_of_compiled_laws_runs_whole_rollouts_and_equals_the_sequential_runs(lib, arms):
    """Whole rollouts over the threads (no per-sample barrier), one diverging among them; the same Results
    as one simulate call each, and as the lockstep batch of the same laws in Python."""
    _, plant, ref = arms[1]
    T = 1e-3
    G = 1.0 if plant.gear_ratio is None else plant.gear_ratio
    base = fa.control.registry.get("pd_gravity").default(plant, sample_time=T, reference=ref)
    plants = [plant.perturbed(0.15, seed=s, only=("stiffness", "rotor_inertia")) for s in range(4)] + [plant]
    design = fa.control.registry.get("hinf_rigid").default(plant, sample_time=T, reference=ref).design
    flexible, _ = checked_law("hinf_flexible", plant, sample_time=T, reference=ref)
    # (the H∞ laws log s, and q2d, s_m, t_robust: written by the kernels)
    makers = [lambda p: PDGravity(p, kp=base.kp, kv=base.kv)] * 2 + [lambda p: RigidHinf(p, design)] \
        + [lambda p: FlexibleHinf(p, flexible.design, kp=flexible.kp, feedback="motor", gravity="estimate")] \
        + [lambda p: MotorPD(p, kp=2e5 / G, kv=2e3 / G)]
    for threads in (1, 2):
        laws = [make(p) for make, p in zip(makers, plants, strict=True)]
        loops = [ClosedLoop(p, c, ref, sample_time=T, sensors=Sensors()) for p, c in zip(plants, laws, strict=True)]
        assert all(Kernel(loop, sample_grid(ref, None, T)).compiled is not None for loop in loops)
        batch = simulate_batch(plants, laws, ref, sample_time=T, threads=threads)
        python = simulate_batch(plants, [_python_twin(make(p)) for make, p in zip(makers, plants, strict=True)],
                                ref, sample_time=T, threads=threads)
        assert [r.meta["status"] for r in batch] == ["ok"] * 4 + ["diverged"]
        for b, (make, p) in enumerate(zip(makers, plants, strict=True)):
            alone = simulate(p, make(p), ref, sample_time=T, on_divergence="return")
            _same(batch[b], alone)
            _same(python[b], alone)


def test_twins_copied_from_a_first_twin_step_like_a_fresh_one(lib, arms):
    from flexarm.sim import _native

    _, plant, ref = arms[1]
    fresh = _native.NativePlant(plant, lib)
    copy = _native.NativePlant(plant, lib, like=fresh)
    x = plant.state(ref(0.0).q, ref(0.0).dq, None, ref(0.0).dq)
    u = np.linspace(-5, 5, plant.n)
    a, bad_a = fresh.rk4(x, u, 1e-4, 7)
    b, bad_b = copy.rk4(x, u, 1e-4, 7)
    assert bad_a == bad_b == -1
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - x).max() > 1e-6  # it moved
