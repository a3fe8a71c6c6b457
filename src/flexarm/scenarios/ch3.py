"""Chapter 3 scenarios: the adaptive law with link and motor feedback (experiments 3.1-3.3 of section 3.5
on the one-link arm of Table 2.1, and an any-URDF case on a flexible panda).

Reference (section 3.5): the speed pattern q̈1d = 140 (V/T0) τ³(1-τ)³ with T0 = 0.08 s (the printed
formula lacks the amplitude and 1/T0⁴, see :class:`~flexarm.trajectories.SpeedPattern`). The thesis gives
neither V nor the cruise time (Fig. 3.1 only): flexarm uses V = 3 rad/s, 0.3 s cruise, 0.4 s dwell (a
1.14 rad move), repeated back and forth ``repetitions`` times so that the adaptation can be watched
learning. Sample time 2 ms (the thesis's rate of 5.7; chapter 3 gives none), digital differentiation of
q2d as in the experiments. Gains of 3.5: Λ = 10 I, K_D = 40 I, M_pu⁻¹ = diag(0.5, 0.3, 0.3) for
P_u = [Ks, J1, D1]; P_k = [Jm, Dm] known; mismatched start P̂_u(0) = [25000, 0, 0].
"""

from __future__ import annotations

import numpy as np

from flexarm.control.adaptive import AdaptiveController
from flexarm.flexjoint import thesis
from flexarm.scenarios import Scenario, scenario
from flexarm.scenarios.baselines import flexible_panda
from flexarm.trajectories import JointMove, SpeedPattern

#: Sample time of the one-link experiments [s].
CH3_T = 0.002
#: P̂_u(0) of experiments 3.2 and 3.3 ([Ks, J1, D1] = [Ks1, ZZ1, D1]).
MISMATCHED_START = {"Ks1": 25000.0, "ZZ1": 0.0, "D1": 0.0}
#: M_pu⁻¹ of experiment 3.3.
THESIS_GAIN = {"Ks1": 0.5, "ZZ1": 0.3, "D1": 0.3}


def speed_pattern(repetitions: int = 6) -> SpeedPattern:
    """The 3.5 move (V = 3 rad/s, 0.3 s cruise, 0.4 s dwell), back and forth ``repetitions`` times."""
    return SpeedPattern(3.0, 0.3, dwell=0.4, repetitions=repetitions)


def experiment(kind: str, *, derivatives: str = "digital", sample_time: float = CH3_T, repetitions: int = 6,
               gain=None, lambda1: float | None = None, lambda2: float = 0.0) -> Scenario:
    """Experiment 3.1 (``"exact"``), 3.2 (``"mismatched"``) or 3.3 (``"adaptive"``) on thesis.one_link()."""
    plant = thesis.one_link()
    start = None if kind == "exact" else MISMATCHED_START
    g = (THESIS_GAIN if gain is None else gain) if kind == "adaptive" else 0.0
    ctl = AdaptiveController(plant, sample_time=sample_time, lam=10.0, kd1=40.0, kd2=40.0,
                             unknown=("stiffness", "link"), adaptation_gain=g, initial_estimate=start,
                             lambda1=lambda1, lambda2=lambda2, derivatives=derivatives, truth=plant)
    number = {"exact": "3.1", "mismatched": "3.2", "adaptive": "3.3"}[kind]
    claims = {
        "exact": "follows the desired trajectory quite well with a small vibration (Fig. 3.2)",
        "mismatched": "tracking error and vibration become considerably large (Fig. 3.3)",
        "adaptive": "error starts like 3.2, shrinks with adaptation to almost that of 3.1; estimates bounded, "
                    "smooth (Fig. 3.4)",
    }
    return Scenario(f"ch3.exp3_{number[-1]}", plant, ctl, speed_pattern(repetitions), {"sample_time": sample_time},
                    description=f"Experiment {number}: adaptive law of ch. 3 on the one-link arm, "
                                f"{'adaptation on' if kind == 'adaptive' else 'adaptation off'}, "
                                f"P̂_u(0) = {'P' if start is None else '[25000, 0, 0]'}.",
                    thesis=claims[kind])


@scenario("ch3.exp3_1", "one link (Table 2.1), ch. 3 law, adaptation off, exact parameters (non-adaptive 1), 2 ms")
def exp3_1() -> Scenario:
    return experiment("exact")


@scenario("ch3.exp3_2", "one link, ch. 3 law, adaptation off, P̂u = [25000, 0, 0] (non-adaptive 2), 2 ms")
def exp3_2() -> Scenario:
    return experiment("mismatched")


@scenario("ch3.exp3_3", "one link, ch. 3 adaptive law, M_pu⁻¹ = diag(0.5, 0.3, 0.3), P̂u(0) = [25000, 0, 0], 2 ms")
def exp3_3() -> Scenario:
    return experiment("adaptive")


# ----------------------------------------------------------------------------- any URDF: flexible panda
#: Panda case: sample time [s]. Digital differentiation at 1 ms is not stable on this arm (the
#: second difference of q2d feeds Jm q̈2d back at 1/T²); 0.5 ms is.
PANDA_T = 0.0005
PANDA_STEP = np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6])


def panda(adaptive: bool = True, *, repetitions: int = 2, gain: float = 2.0, error: float = -0.5,
          sample_time: float = PANDA_T, derivatives: str = "digital") -> Scenario:
    """Flexible panda (60 rad/s lowest joint mode, gravity), link parameters ``error`` (relative, every
    body's inertial parameters scaled by 1 + error) wrong, stiffness and motor known; a septic joint move
    q0 → q0 + step → q0 repeated ``repetitions`` times (1 s per leg, 0.25 s dwells).

    Gains: Λ = 10, K_D1 = 30 diag(M(q0)) (per-joint bandwidth; the one-link K_D1 = 40 on the 7 g m² wrist
    is far beyond what the sampled loop carries), K_D2 = 20, M_pu⁻¹ = ``gain`` I on [π_b, D]."""
    plant, q0 = flexible_panda()
    model = plant.perturbed({"link_inertia": error})
    wps = [q0] + [q0 + PANDA_STEP if k % 2 == 0 else q0 for k in range(2 * repetitions)]
    ref = JointMove(np.array(wps), 1.0, dwell=0.25, order=7)
    ctl = AdaptiveController(model, sample_time=sample_time, lam=10.0, kd1=30.0 * np.diag(plant.arm.M(q0)),
                             kd2=20.0, unknown=("link",), adaptation_gain=gain if adaptive else 0.0,
                             derivatives=derivatives, truth=plant)
    name = "ch3.panda_adaptive" if adaptive else "ch3.panda_fixed"
    return Scenario(name, plant, ctl, ref, {"sample_time": sample_time},
                    description=f"Flexible panda, link parameters {100 * error:+.0f} %, ch. 3 law, adaptation "
                                f"{'on' if adaptive else 'off'}, {repetitions} round trips.",
                    thesis="Theorem 3.3.1 on any URDF: tracking error converges with adaptation.")


@scenario("ch3.panda_adaptive", "flexible panda with gravity, link parameters -50 %, ch. 3 adaptive law, 0.5 ms")
def panda_adaptive() -> Scenario:
    return panda(True)


@scenario("ch3.panda_fixed", "flexible panda with gravity, link parameters -50 %, ch. 3 law with adaptation off")
def panda_fixed() -> Scenario:
    return panda(False)
