"""RK4 step sizing by a rigorous bound (#18 goal 4): the bound is above every point's largest |λ|, only the
points whose bound could change the substep count are computed, and every substep count (and, on the
arms below, the reported |λ|max bit for bit) is the one of all eigenvalues at every point."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import flexarm as fa
from _cases import ZeroTorque
from flexarm.flexjoint import thesis, with_drives
from flexarm.scenarios.baselines import flexible_panda, serial_chain
from flexarm.sim import ClosedLoop, Sensors, sizing
from flexarm.sim.loop import fastest_mode, mode_points
from flexarm.trajectories import rest_to_rest

SAMPLE_TIMES = (0.0005, 0.001, 0.002, 0.005)


def exact_all(stack) -> np.ndarray:
    """max |λ| per point from all eigenvalues (the sizing before the bound), with one BLAS thread (a
    multi-threaded OpenBLAS on a shared machine stalls on these small problems)."""
    with sizing.one_blas_thread():
        return sizing.exact_magnitudes(*stack)


@pytest.fixture(scope="module")
def arms():
    """(name, plant, reference) of the thesis robots, panda, ur5 with drives and a 28-link chain."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDF-damping notices
        panda, q0 = flexible_panda()
        ur5 = with_drives(fa.load("ur5"))
    scara, one = thesis.scara2(), thesis.one_link()
    long = serial_chain(28)
    return [("one_link", one, rest_to_rest(0.0, 0.5, 1.0)),
            ("scara2", scara, rest_to_rest(scara.arm.neutral(), scara.arm.neutral() + np.array([0.3, -0.8]), 1.0)),
            ("panda", panda, rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 1.5, order=7)),
            ("ur5", ur5, rest_to_rest(ur5.arm.neutral(), ur5.arm.neutral() + 0.3, 1.0)),
            ("chain28", long, rest_to_rest(long.arm.neutral(), long.arm.neutral() + 0.1, 1.0))]


def test_the_substep_counts_are_those_of_all_eigenvalues(arms):
    """At four sample times on five arms: ClosedLoop's substeps equal ceil(T·max|λ|/0.5) with max|λ| from all
    eigenvalues at all 16 points (the sizing before the bound), and its |λ|max equals that max bit for bit;
    at 1 ms a single point is computed exactly on every arm (the bound settles the other 15)."""
    for name, plant, ref in arms:
        qs = mode_points(ref)
        stack = sizing.linearised_stack(plant, qs)
        exact = float(exact_all(stack).max())  # the old sizing, computed here as the reference
        for T in SAMPLE_TIMES:
            old = max(1, int(np.ceil(T * exact / sizing.RK4_STEP_FACTOR)))
            lam, computed = sizing.sizing_magnitude(*stack, T)
            assert lam == exact, (name, T, lam, exact)
            loop = ClosedLoop(plant, ZeroTorque(plant.n), ref, sample_time=T, sensors=Sensors())
            assert loop.substeps == old, (name, T)
            assert loop.fastest == exact
            if T == 0.001:
                assert computed == 1, (name, computed)


def test_a_bound_near_the_next_count_computes_the_points_it_cannot_settle(arms):
    """ur5 with drives (its 16 points within 1.5e-3 of each other, bounds 1.1e-4 above): T chosen so that
    T·max|λ|/0.5 sits 1e-9 below 3, the six points whose bound asks 4 substeps are computed (measured:
    bounds 3.9e-5 to 1.1e-4 above the max) and the count stays the exact 3; 1e-3 below 3, the bound settles
    all but the top point."""
    _, plant, ref = arms[3]
    stack = sizing.linearised_stack(plant, mode_points(ref))
    exact = float(exact_all(stack).max())
    bounds = sizing.magnitude_bounds(*stack)
    for below, computed_expected in ((1e-9, 6), (1e-3, 1)):
        T = (3.0 - below) * sizing.RK4_STEP_FACTOR / exact
        assert sizing.substeps_for(T, exact) == 3
        lam, computed = sizing.sizing_magnitude(*stack, T)
        assert lam == exact and computed == computed_expected
        assert computed == max(1, int(np.sum(sizing.substeps_for(T, bounds) > 3)))
        assert ClosedLoop(plant, ZeroTorque(plant.n), ref, sample_time=T, sensors=Sensors()).substeps == 3


def _random_plants():
    """Plants with drives varied at random (stiffness, rotor inertia, dampings over decades), including an
    overdamped rotor (Jm = 1e-9: the real pole Dm/Jm is the fastest) and springs soft enough that gravity
    makes K_f indefinite."""
    rng = np.random.default_rng(7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        panda, _ = flexible_panda()
        ur5 = with_drives(fa.load("ur5"), link_damping="keep")
    scara = thesis.scara2()
    out = [scara, scara.replace(rotor_inertia=[1.8, 1e-9]), panda, ur5, serial_chain(12),
           panda.replace(stiffness=panda.stiffness * 1e-3)]
    for base in (scara, panda, ur5):
        for _ in range(3):
            n = base.n
            out.append(base.replace(stiffness=base.stiffness * 10 ** rng.uniform(-2, 1, n),
                                    rotor_inertia=base.rotor_inertia * 10 ** rng.uniform(-2, 1, n),
                                    link_damping=base.link_damping * 10 ** rng.uniform(-1, 2, n)
                                    + rng.uniform(0, 1, n),
                                    motor_damping=base.motor_damping * 10 ** rng.uniform(-1, 2, n)))
    return out, rng


def test_the_bound_is_above_the_largest_eigenvalue_at_random_configurations():
    """20 random configurations within the joint limits of 15 plants: bound >= max|λ| of all eigenvalues at
    every point (never a less stable step); on the lightly damped stock arms it is within 1e-3 of it (the
    bound is the undamped fastest frequency), on the overdamped rotor within 1e-4 (δ = Dm/Jm)."""
    plants, rng = _random_plants()
    for i, plant in enumerate(plants):
        qs = np.array([plant.arm.random_configuration(rng) for _ in range(20)])
        stack = sizing.linearised_stack(plant, qs)
        exact = exact_all(stack)
        bound = sizing.magnitude_bounds(*stack)
        assert bound is not None
        assert np.all(bound >= exact), (plant.name, i, (bound / exact - 1).min())
        if i in (0, 2, 3, 4):
            assert np.all(bound <= exact * (1 + 1e-3)), (plant.name, (bound / exact - 1).max())
        if i == 1:
            assert np.all(bound <= exact * (1 + 1e-4))  # measured 1.9e-5: the pole is Dm/Jm - Ks/Dm
    # the indefinite case exercises κ₋: gravity beats the softened springs somewhere
    soft = plants[5]
    stack = sizing.linearised_stack(soft, np.array([soft.arm.random_configuration(rng) for _ in range(20)]))
    Linv = np.linalg.inv(np.linalg.cholesky(stack[0]))
    assert np.linalg.eigvalsh(Linv @ stack[2] @ np.swapaxes(Linv, -1, -2)).min() < 0


def test_without_usable_bounds_every_point_is_computed():
    """A non-symmetric K_f (not a linearised plant's) or a singular M_f: no bound, every point computed by
    the exact path (same value as magnitudes)."""
    scara = thesis.scara2()
    qs = np.array([scara.arm.neutral(), scara.arm.neutral() + 0.4])
    Mf, Df, Kf = sizing.linearised_stack(scara, qs)
    skew = Kf.copy()
    skew[:, 0, 1] += 1e-3 * np.abs(Kf).max()
    assert sizing.magnitude_bounds(Mf, Df, skew) is None
    lam, computed = sizing.sizing_magnitude(Mf, Df, skew, 0.001)
    assert computed == 2 and lam == float(sizing.magnitudes(Mf, Df, skew).max())
    singular = Mf.copy()
    singular[:, -1, -1] = 0.0
    assert sizing.magnitude_bounds(singular, Df, Kf) is None


def test_fastest_mode_with_a_sample_time_is_the_sizing_value(arms):
    """``fastest_mode(..., sample_time=T)`` is what ClosedLoop sizes with; without it, all points as before."""
    _, plant, ref = arms[3]
    stack = sizing.linearised_stack(plant, mode_points(ref))
    assert fastest_mode(plant, ref, sample_time=0.001) == sizing.sizing_magnitude(*stack, 0.001)[0]
    assert fastest_mode(plant, ref) == float(exact_all(stack).max())


def test_plants_sized_together_get_the_values_of_one_by_one(arms):
    """``sizing_magnitudes`` over many stacks (the bounds, the top points and the other points each in one
    stacked call) and ``fastest_modes`` (the link terms once per arm) give every plant the value and the count
    of ``sizing_magnitude`` one by one, bit for bit: plants of one arm with random drives, an arm of another
    size among them (sized one by one), a stack without usable bounds, a rigid plant, and a sample time at which
    some plants must compute more than their top point."""
    from flexarm.flexjoint.rigid_plant import RigidPlant
    from flexarm.sim.loop import fastest_modes

    plants, _ = _random_plants()
    _, ur5, ref = arms[3]
    qs = mode_points(ref)
    family = [p for p in plants if p.arm is ur5.arm or p.n == ur5.n] + [ur5]
    assert len({id(p.arm) for p in family}) < len(family)  # some share their arm: its terms are reused
    exact = float(exact_all(sizing.linearised_stack(ur5, qs)).max())
    near = (3.0 - 1e-9) * sizing.RK4_STEP_FACTOR / exact  # ur5 itself computes 6 points here
    stacks = sizing.linearised_stacks(family, qs)
    for plant, stack in zip(family, stacks, strict=True):
        for got, want in zip(stack, sizing.linearised_stack(plant, qs), strict=True):
            np.testing.assert_array_equal(got, want)
    skew = tuple(a.copy() for a in stacks[0])
    skew[2][:, 0, 1] += 1e-3 * np.abs(skew[2]).max()
    _, panda, panda_ref = arms[2]
    other = sizing.linearised_stack(panda, mode_points(panda_ref))  # 7 joints: shapes differ
    for T in (*SAMPLE_TIMES, near):
        one_by_one = [sizing.sizing_magnitude(*stack, T) for stack in stacks]
        assert sizing.sizing_magnitudes(stacks, T) == one_by_one
        assert sizing.sizing_magnitudes([*stacks, skew], T) == [*one_by_one, sizing.sizing_magnitude(*skew, T)]
        assert sizing.sizing_magnitudes([*stacks, other], T) == [*one_by_one, sizing.sizing_magnitude(*other, T)]
        if T == near:
            assert one_by_one[-1][1] == 6 and all(count >= 1 for _, count in one_by_one)
    mixed = [*family, RigidPlant(ur5.arm)]
    for T in (0.001, near):
        assert fastest_modes(mixed, qs, T) == [fastest_mode(p, configurations=qs, sample_time=T) for p in mixed]
