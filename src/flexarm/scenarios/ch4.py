"""Chapter 4 scenarios: the robust law on the one-link arm (section 4.5, cases 1-3), each without
("plain": the nominal law, U = 0) and with the robust terms, uncertainty in both directions.

* case 1 / case 2: every parameter of the controller's model (Ks, J1, D1, Jm, Dm) off by 30 % / 50 % in the
  thesis's sense |P - P̄|/P̄ = r: ``light`` has P̄ = P/(1 + r) (model too light / soft), ``heavy`` has
  P̄ = P/(1 - r); bounds ρ_i = r |P̄_i| on every parameter (the truth lies on the bound).
* case 3: exact model, a 2 kg point load added suddenly at the tip (0.5 m from the axis on the bundled
  one-link bar: +0.5 kg m² on J1 = 0.618, i.e. +81 %, beyond the 50 % bound) at t = 0.6 s, during the
  dwell after the first move, so that the return move carries it ("picks up the object and returns").
  Bounds as in the thesis's experiments: 50 % on the link parameters and Ks, 0 on the motor.

Reference and gains as in chapter 3 (section 4.5: "the desired trajectory is also the same"; Λ = 10,
K_D = 40), two moves (out and back), 2 ms, digital differentiation.

γ1, γ2: δ(t) = γ1 e^(-γ2 t) (see :mod:`flexarm.control.robust`). The printed γ1 = 0.01, γ2 = 0.1 makes
the per-parameter terms near-switches; differentiated twice into q̈2d they chatter (large Δu). The
default here is :data:`GAMMA1` (from the γ study in tests/test_ch4.py), at which the robust terms reduce
the error in every case without chatter; ``gamma1=0.01`` reproduces the print.
"""

from __future__ import annotations

from flexarm.control.robust import RobustController
from flexarm.flexjoint import thesis
from flexarm.scenarios import Scenario, scenario
from flexarm.scenarios.ch3 import speed_pattern

#: Sample time [s].
CH4_T = 0.002
#: Default boundary layer γ1 and decay γ2 (the print: 0.01, 0.1).
GAMMA1, GAMMA2 = 10.0, 0.1
THESIS_GAMMA1, THESIS_GAMMA2 = 0.01, 0.1
#: Time at which the 2 kg load of case 3 is attached [s], and its mass [kg].
LOAD_TIME, LOAD_MASS = 0.6, 2.0
PERTURBABLE = ("stiffness", "link_inertia", "link_damping", "rotor_inertia", "motor_damping")


def nominal(r: float, direction: str):
    """The controller's model for ``r`` uncertainty: truth = P̄ (1 + r) (``light``) or P̄ (1 - r) (``heavy``)."""
    truth = thesis.one_link()
    factor = {"light": 1.0 / (1.0 + r), "heavy": 1.0 / (1.0 - r)}[direction]
    return truth.perturbed(dict.fromkeys(PERTURBABLE, factor - 1.0))


def case(number: int, direction: str | None = None, *, robust: bool = True, gamma1: float = GAMMA1,
         gamma2: float = GAMMA2, derivatives: str = "digital", sample_time: float = CH4_T,
         repetitions: int = 2) -> Scenario:
    """Section 4.5 case ``number`` (1: 30 %, 2: 50 %, 3: 2 kg load); ``direction`` 'light'/'heavy' for 1-2."""
    truth = thesis.one_link()
    if number in (1, 2):
        r = {1: 0.3, 2: 0.5}[number]
        if direction not in ("light", "heavy"):
            raise ValueError("cases 1 and 2 need direction 'light' or 'heavy'")
        model, plant = nominal(r, direction), truth
        rel = {"stiffness": r, "link": r, "motor": r}
        what = f"{100 * r:.0f} % uncertainty, model too {direction}"
        tag = f"case{number}_{direction}"
    elif number == 3:
        model = truth
        plant = truth.with_payload("tip", LOAD_MASS, at_time=LOAD_TIME)
        rel = {"stiffness": 0.5, "link": 0.5}
        what = f"{LOAD_MASS:g} kg load at the tip (0.5 m) from t = {LOAD_TIME} s"
        tag = "case3"
    else:
        raise ValueError(f"case number must be 1, 2 or 3, got {number}")
    ctl = RobustController(model, sample_time=sample_time, lam=10.0, kd1=40.0, kd2=40.0,
                           relative_bounds=rel if robust else None, gamma1=gamma1, gamma2=gamma2,
                           derivatives=derivatives, truth=plant)
    name = f"ch4.{tag}_{'robust' if robust else 'plain'}"
    fig = {1: "4.1/4.2", 2: "4.3/4.4", 3: "4.5/4.6"}[number]
    return Scenario(name, plant, ctl, speed_pattern(repetitions), {"sample_time": sample_time},
                    description=f"Section 4.5 case {number}: {what}; robust terms {'on' if robust else 'off'}"
                                + (f" (γ1 = {gamma1:g}, γ2 = {gamma2:g})" if robust else ""),
                    thesis=f"Figs. {fig}: the robust terms make tracking error and vibration rather small")


def _register(number: int, direction: str | None, robust: bool):
    tag = f"case{number}" + (f"_{direction}" if direction else "")
    what = {1: "30 %", 2: "50 %", 3: "2 kg load"}[number] + (f", model too {direction}" if direction else "")
    name = f"ch4.{tag}_{'robust' if robust else 'plain'}"

    @scenario(name, f"one link, ch. 4 law {'with' if robust else 'without'} robust terms, {what}, 2 ms")
    def build() -> Scenario:
        return case(number, direction, robust=robust)

    build.__name__ = name.replace(".", "_")
    return build


for _n, _d in ((1, "light"), (1, "heavy"), (2, "light"), (2, "heavy"), (3, None)):
    for _robust in (False, True):
        _register(_n, _d, _robust)
