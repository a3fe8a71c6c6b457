"""Chapter 6 scenarios: robust H∞ control of the flexible-joint SCARA, section 6.5, cases 1-3.

Each case exists with link + motor feedback, (6.4.6), and with motor feedback only, (6.4.13):
``ch6.case1_link``, ``ch6.case1_motor_only``, ..., ``ch6.case3_motor_only``.

* plant: Table 2.2 (:func:`flexarm.flexjoint.thesis.scara2`); model: Table 6.1 nominal values
  (:func:`~flexarm.flexjoint.thesis.scara2_nominal`, built from the physical values, not the printed M0);
  robust-term bounds: Table 6.1's Δ's (:func:`~flexarm.flexjoint.thesis.scara2_bounds`; the joint-2
  stiffness interval misses the truth, see THESIS_NOTES);
* reference: the chapter-5 square with the **smooth** (C⁴, ninth-order) profile: (6.4.3) differentiates
  q1d four times, and the literal quintic profile is only C² (its jerk jumps at every corner, so q̈2d would
  see impulses there);
* design: (γ, R) of the case, β1 = 500, β2 = 10, T0 and S from the formula (residual of (6.3.18) ~1e-16), not
  the printed T0 (see :func:`flexarm.control.hinf_design.formula_vs_print`);
* K_p: :func:`flexarm.control.hinf.kp_rule` (the thesis gives none);
* robust terms: boundary-layer form, φ = 0.05 rad/s (the literal switch chatters under a zero-order hold);
* sample time: the thesis gives none. Per case, both laws run at the same rate, the largest "round" value
  below both laws' limits from the sampled-data check (:data:`SAMPLED_LIMITS`): 1 ms, 0.25 ms, 0.05 ms
  (case 1 link fails from 2.08 ms: the boundary layer's slope ρ|y|/φ while accelerating).
  Each law declares its own limit as ``max_sample_time``.
"""

from __future__ import annotations

import functools

from flexarm.control.hinf import FlexibleHinf, kp_rule
from flexarm.control.hinf_design import THESIS_CASES, thesis_design
from flexarm.flexjoint import thesis
from flexarm.scenarios import Scenario, scenario
from flexarm.trajectories import cartesian_square

#: Largest sample time [s] the sampled-data check accepts (spectral radius of the linearised one-period
#: map < 1 at t = 0.01, 0.1, 0.2 s; the last T before the first failure scanning upward in 5 % steps), per
#: case and feedback, with the scenario's K_p and boundary layer. Measured by ``slowest_sample_time``
#: (tests/test_ch6.py re-checks the bracket T/1.05 stable, 1.05 T unstable; the slow study re-scans).
SAMPLED_LIMITS = {
    (1, "link"): 1.98e-3, (1, "motor"): 2.79e-3,
    (2, "link"): 3.27e-4, (2, "motor"): 6.17e-4,
    (3, "link"): 8.73e-5, (3, "motor"): 1.35e-4,
}
#: The sample time the scenarios use per case (same for both laws, below both limits).
SAMPLE_TIMES = {1: 1e-3, 2: 2.5e-4, 3: 5e-5}
#: Boundary layer of the robust terms [rad/s].
BOUNDARY = 0.05

_CLAIMS = ("6.5: (1) stable with the sufficient condition satisfied; (2) smaller γ attenuates better; "
           "(3) motor-only errors 'almost the same' as with link information.")


@functools.cache
def _kp(case: int, feedback: str) -> float:
    return kp_rule(thesis.scara2_nominal(), thesis_design(case), cartesian_square(profile="smooth"),
                   feedback=feedback, bounds=thesis.scara2_bounds())[0]


def controller(case: int, feedback: str, *, robust: str = "boundary", boundary: float = BOUNDARY,
               kp=None, design=None, declare_limit: bool = True) -> FlexibleHinf:
    """The law of a case (fresh instance); ``design`` overrides the formula design (e.g. the printed T0).
    With the scenario's settings and ``declare_limit`` the law declares ``max_sample_time`` (the
    sampled-data limit of :data:`SAMPLED_LIMITS`), so the runner refuses a slower rate."""
    law = FlexibleHinf(thesis.scara2_nominal(), design or thesis_design(case),
                       kp=_kp(case, feedback) if kp is None else kp, feedback=feedback,
                       bounds=thesis.scara2_bounds(), robust=robust, boundary=boundary)
    if declare_limit and kp is None and design is None and robust == "boundary" and boundary == BOUNDARY:
        law.max_sample_time = SAMPLED_LIMITS[(case, feedback)]
    return law


def build(case: int, feedback: str, **law_options) -> Scenario:
    """Scenario of a case (1-3) with ``feedback`` "link" (6.4.6) or "motor" (6.4.13)."""
    gamma, r = THESIS_CASES[case]
    label = "link" if feedback == "link" else "motor_only"
    name = f"ch6.case{case}_{label}"
    law = controller(case, feedback, **law_options)
    return Scenario(
        name, thesis.scara2(), law, cartesian_square(profile="smooth"), {"sample_time": SAMPLE_TIMES[case]},
        description=(f"SCARA square (smooth profile), truth Table 2.2, model Table 6.1; robust H∞ law "
                     f"{'(6.4.6) with link and motor feedback' if feedback == 'link' else '(6.4.13), motor only'}; "
                     f"γ = {gamma}, R = {r} I, β = (500, 10), K_p = {law.kp[0]:g}, "
                     f"T = {SAMPLE_TIMES[case] * 1e3:g} ms"),
        thesis=_CLAIMS,
    )


def _register(case: int, feedback: str) -> None:
    label = "link" if feedback == "link" else "motor_only"
    gamma, r = THESIS_CASES[case]
    summary = (f"SCARA square, robust H∞ {'(6.4.6) link+motor' if feedback == 'link' else '(6.4.13) motor only'}, "
               f"case {case} (γ={gamma}, R={r}), {SAMPLE_TIMES[case] * 1e3:g} ms")

    @scenario(f"ch6.case{case}_{label}", summary)
    def factory() -> Scenario:
        return build(case, feedback)

    factory.__name__ = f"case{case}_{label}"
    globals()[factory.__name__] = factory


for _case in (1, 2, 3):
    for _fb in ("link", "motor"):
        _register(_case, _fb)


def case_row(case: int, feedback: str, **law_options) -> dict:
    """Run one case and return its figures of merit (max/RMS link error [deg], max Cartesian error [m],
    max |u|, RMS Δu, sample time, K_p, status)."""
    sc = build(case, feedback, **law_options)
    res = sc.run(on_divergence="return")
    m = res.metrics()
    return {"case": case, "feedback": feedback, "gamma": THESIS_CASES[case][0], "kp": float(sc.controller.kp[0]),
            "sample_time": sc.settings["sample_time"], "status": res.status,
            "max_link_error_deg": m["max_link_error_deg"], "rms_link_error_deg": m["rms_link_error_deg"],
            "max_cartesian_error_m": m.get("max_cartesian_error_m"), "max_abs_u": m["max_abs_u"],
            "rms_du": m["rms_du"], "wall_time": res.meta["wall_time"]}


def case_table(**law_options) -> list[dict]:
    """All six runs of section 6.5 (cases 1-3, link and motor only)."""
    return [case_row(c, fb, **law_options) for c in (1, 2, 3) for fb in ("link", "motor")]
