"""Excitation design (issue #19 item 1): the self-collision margin and the D-criterion."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import flexarm
from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis
from flexarm.identify import check_limits, condition_number, design_excitation, log_det, random_excitation
from flexarm.identify.excitation import COLLISION_MARGIN, COLLISION_POINTS, min_self_distance

#: The margin is imposed at COLLISION_POINTS instants per period of the highest harmonic; between them the
#: distance may dip by up to (relative speed of the two hulls) × (half the spacing): the tests recompute it on
#: an 8x finer grid and allow this much below the margin [m] (observed on panda: < 0.2 mm).
BETWEEN_INSTANTS = 1e-3
FINER = 8


@pytest.fixture(scope="module")
def panda():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # load notices
        arm = flexarm.load("panda")
    assert arm.self_collision_pairs  # builds the collision hulls once
    return arm


def _fine_min(ref, arm):
    return min_self_distance(ref, arm, FINER * COLLISION_POINTS * ref.harmonics)


def _assert_limits(ref, arm, plant=None, margin=0.8):
    use = check_limits(ref, arm, plant=plant, points=1500, collision=False)
    for kind in ("position", "velocity", "effort"):
        assert np.all(np.nan_to_num(use[kind]) <= margin + 1e-9), (kind, use[kind])


def test_self_collision_distance_excludes_adjacent_links_and_detects_a_fold(panda):
    pairs = set(panda.self_collision_pairs)
    assert panda.self_collision_notice is None
    for a, b in (("panda_link1", "panda_link2"), ("panda_link0", "panda_link1"), ("panda_link7", "panda_hand"),
                 ("panda_link6", "panda_link7"), ("panda_link7", "panda_leftfinger")):  # touch by construction
        assert (a, b) not in pairs and (b, a) not in pairs
    assert ("panda_link5", "panda_link7") in pairs and ("panda_link0", "panda_hand") in pairs
    lo, hi = panda.position_limits
    mid = 0.5 * (lo + hi)
    folded = mid.copy()
    folded[3] = lo[3]  # the elbow folded fully: the hand comes down onto the base
    d = panda.self_collision_distance(np.array([mid, folded]))
    assert d.minimum.shape == (2,) and d.distances.shape == (2, len(panda.self_collision_pairs))
    assert d.minimum[0] > COLLISION_MARGIN  # the centre of the ranges is clear of the margin
    assert d.minimum[1] < 0, d.pair[1]  # overlapping hulls: penetration depth
    assert "panda_link0" in d.pair[1]
    np.testing.assert_array_equal(panda.joints_between("panda_link5", "panda_link7"), [5, 6])


def test_no_collision_geometry_is_said_not_silent(panda):
    bare = RigidArm(panda.model, name="bare panda")
    with pytest.warns(UserWarning, match="no collision geometry"):
        assert bare.self_collision_distance(bare.neutral()) is None
    scara = thesis.scara2()  # two links, parent and child: no pair to check
    assert scara.arm.self_collision_pairs == ()
    with pytest.raises(ConfigError, match="collision_margin"):
        design_excitation(scara.arm, plant=scara, harmonics=2, starts=1, iterations=1, collision_margin=0.02)


def test_designed_excitation_keeps_the_collision_margin_and_beats_random(panda):
    design = design_excitation(panda, harmonics=3, starts=2, iterations=2, criterion_samples=20)
    assert design.collision_margin == COLLISION_MARGIN and "kept" in design.collision_note
    assert design.limit_use["min_distance"] >= COLLISION_MARGIN
    low, pair = _fine_min(design.reference, panda)
    assert low >= COLLISION_MARGIN - BETWEEN_INSTANTS, (low, pair)
    _assert_limits(design.reference, panda)
    # stated factor: κ at least 2x below the median of random series of the same bandwidth (3 harmonics of
    # 0.2 Hz), scaled to the same limits and the same collision margin
    random = [condition_number(random_excitation(panda, harmonics=3, seed=s, collision_margin=COLLISION_MARGIN),
                               panda, 20) for s in range(4)]
    assert design.condition < np.median(random) / 2.0, (design.condition, random)


def test_random_excitation_is_shrunk_into_the_collision_margin(panda):
    violated = 0
    for seed in range(4):
        free = random_excitation(panda, harmonics=3, seed=seed)
        kept = random_excitation(panda, harmonics=3, seed=seed, collision_margin=COLLISION_MARGIN)
        violated += _fine_min(free, panda)[0] < COLLISION_MARGIN - BETWEEN_INSTANTS
        assert _fine_min(kept, panda)[0] >= COLLISION_MARGIN - BETWEEN_INSTANTS
        _assert_limits(kept, panda)
    assert violated >= 1  # the margin was active on some of them


def test_d_optimal_design_beats_random_and_respects_limits():
    scara = thesis.scara2()
    design = design_excitation(scara.arm, plant=scara, iterations=5, starts=2, seed=0, criterion="d_optimal")
    assert design.criterion == "d_optimal" and design.collision_margin is None
    assert "no self-collision margin applied" in design.collision_note
    assert design.log_det == pytest.approx(log_det(design.reference, scara.arm))
    random = [log_det(random_excitation(scara.arm, plant=scara, seed=s), scara.arm) for s in range(8)]
    # stated factor: det(WᵀW / M) at least 10x the median random series' of the same bandwidth (5 harmonics
    # of 0.2 Hz), scaled to the same limits
    assert design.log_det > np.median(random) + np.log(10.0), (design.log_det, random)
    _assert_limits(design.reference, scara.arm, scara)
    with pytest.raises(ConfigError, match="criterion"):
        design_excitation(scara.arm, criterion="a_optimal")


def test_pairs_closer_than_the_margin_at_the_centre_are_held_to_their_centre_distance(panda):
    margin = 0.05  # above panda_link5-panda_link7's distance at the centre of the ranges (about 2.2 cm)
    design = design_excitation(panda, harmonics=2, starts=1, iterations=1, criterion_samples=20,
                               collision_margin=margin)
    lo, hi = panda.position_limits
    centre = panda.self_collision_distance(0.5 * (lo + hi)).distances[0]
    allowed = np.minimum(margin, centre)
    assert np.any(centre < margin) and "panda_link5-panda_link7" in design.collision_note
    ref = design.reference
    q = ref.sample(np.linspace(0.0, ref.period, FINER * COLLISION_POINTS * ref.harmonics, endpoint=False))["q"]
    short = panda.self_collision_distance(q).distances.min(axis=0) - allowed
    assert short.min() >= -BETWEEN_INSTANTS, panda.self_collision_pairs[int(np.argmin(short))]
    _assert_limits(ref, panda)
