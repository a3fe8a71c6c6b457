"""The compiled adaptive step of AdaptiveObserverTracking ((5.5.10) inside the law's compiled sample) against
the Python reference path, bit for bit (``np.array_equal``), closed loop.

The step's products are ordered sums on both sides (``flexarm._ordered``: Y_dᵀ ŝ and Bᵀ(·) by columns, P̂ = B σ̂
and the realisation π = π0 + K⁺(π_b - K π0) by rows, left to right), the kernel compiled without FMA. Covered:
the default construction on the thesis SCARA and the 7-DOF panda (the estimate moves, is held off the sliding
surface, and, with Γ raised, reaches the clip box's faces), the other options the compiled step covers
(``adaptation_velocity="observer"``, no on-surface hold, ``prediction_gain``, ``differentiate_estimate``, the
rectangular box without ``scales``), the ones that keep the Python step (``observer_follows_estimate``,
``min_inertia`` without ``scales``), and memory()/set_memory() mid-run (the twin takes P̂ again). No timings
(benchmarks/bench_laws.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from _cases import assert_same_run
from flexarm.control.tracking import AdaptiveObserverTracking
from flexarm.sim import simulate
from flexarm.sim.loop import measurement

T = 0.001
#: Γ_σ of the default × this: the estimate reaches the box's faces within the test's 0.3 s (the default's Γ
#: moves it by ~1e-3 there, a face being 0.15 away)
FAST = 1000.0


def _default(plant, ref, flag, gain=1.0, **changes):
    law = AdaptiveObserverTracking.default(plant, sample_time=T, reference=ref)
    law.native = law.observer.native = flag
    law.gamma = law.gamma * gain
    for key, value in changes.items():
        setattr(law, key, value)
    return law


def _compare(a, b):
    assert a.status == "ok"
    assert_same_run(a, b)


@pytest.mark.parametrize("arm", ["scara2", "panda"])
@pytest.mark.parametrize("gain", [1.0, FAST], ids=["default", "clipped"])
def test_default_construction_steps_in_the_kernel_bit_identically(sliding_kernels, ch5_moves, arm, gain):
    plant, ref = ch5_moves[arm]
    fast, slow = _default(plant, ref, True, gain), _default(plant, ref, False, gain)
    a = simulate(plant, fast, ref, sample_time=T, duration=0.3)
    b = simulate(plant, slow, ref, sample_time=T, duration=0.3)
    assert fast._step and fast._twin is not None and fast._twin_estimate is not None
    assert not slow._step and slow._twin is None
    _compare(a, b)
    S = a.internals["scales"]
    assert np.abs(np.diff(S, axis=0)).max() > 0  # the estimate moves
    held = ~np.any(np.diff(S, axis=0), axis=1)
    assert held.any()  # samples with the step held (off the sliding surface) or clipped
    clipped = np.any((S == fast._c_lo) | (S == fast._c_hi), axis=1)
    assert clipped.any() == (gain == FAST)  # the clip of (5.5.10) was active (only with the raised Γ)
    assert np.array_equal(fast.memory(), slow.memory())
    assert np.array_equal(fast.P_hat, slow.P_hat) and np.array_equal(fast._dP, slow._dP)


def _rectangular(plant, ref, flag, **options):
    """The law on the rectangular box [lower, upper] of the default's physical box (no ``scales``)."""
    d = AdaptiveObserverTracking.default(plant, sample_time=T, reference=ref)
    box = d.default_box
    law = AdaptiveObserverTracking(plant, P0=box.P0, lower=box.lower, upper=box.upper, adaptation=0.02,
                                   K1=d.K1, K2=d.K2, K3=d.K3, K4=d.K4, observer=d.observer, sample_time=T,
                                   acceleration_feedback=0.0, native=flag, **options)
    law.observer.native = flag
    return law


CASES = {
    "observer velocity": ({"adaptation_velocity": "observer", "adapt_on_surface": False}, True),
    "prediction gain": ({"prediction_gain": 0.5}, True),
    "differentiated estimate": ({"differentiate_estimate": True}, True),
    "rectangular box": (None, True),
    "rectangular box, min_inertia": ({"min_inertia": 1e-4}, False),
    "observer follows": ({"follow": True}, False),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_other_options(sliding_kernels, ch5_moves, case):
    """The options the compiled step covers run it, the others keep the Python step; bit-identical either way."""
    plant, ref = ch5_moves["scara2"]
    changes, compiled = CASES[case]
    if changes is None or "min_inertia" in changes:
        extra = changes or {}
        fast, slow = (_rectangular(plant, ref, flag, **extra) for flag in (True, False))
    else:
        fast, slow = (_default(plant, ref, flag, 100.0, **changes) for flag in (True, False))
    a = simulate(plant, fast, ref, sample_time=T, duration=0.2)
    b = simulate(plant, slow, ref, sample_time=T, duration=0.2)
    assert fast._twin is not None and fast._step == compiled
    _compare(a, b)
    assert np.abs(np.diff(a.internals["P_hat"], axis=0)).max() > 0


def test_memory_and_set_memory_mid_run(sliding_kernels, ch5_moves):
    """set_memory (what the sampled-data check perturbs) hands σ̂ and P̂ back to the twin, which realises them
    again; a reset starts over: the compiled replay equals the Python one sample by sample."""
    plant, ref = ch5_moves["panda"]
    res = simulate(plant, _default(plant, ref, False), ref, sample_time=T, duration=0.12)
    ys = [measurement(k * T, {s: res.y[s][k] for s in ("q2", "v2", "a2")}, "replay") for k in range(len(res.t))]
    refs = [ref(k * T) for k in range(len(res.t))]
    outs = []
    for flag in (True, False):
        law = _default(plant, ref, flag)
        rows = []
        for _ in range(2):
            law.reset(0.0, ys[0], refs[0])
            for k, (y, r) in enumerate(zip(ys, refs, strict=True)):
                if k in (40, 80):
                    law.set_memory(law.memory())  # new σ̂, P̂ arrays: the twin is handed them and realises them
                rows.append(np.concatenate([law(k * T, y, r), law.P_hat, law.memory()]))
        outs.append(np.array(rows))
        assert law._step == flag
    a, b = outs
    assert np.all(np.isfinite(a)) and np.array_equal(a, b), f"max |diff| {np.abs(a - b).max():.3g}"
