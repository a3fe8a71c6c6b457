"""The check before the run: a law's sampled-data loop along the reference, retuned or refused.

:func:`checked_law` builds a registered law's default construction (:mod:`flexarm.control.registry`),
evaluates :func:`~flexarm.analysis.sampled_stability` against the model (or the ``plant`` given) at a few
instants of the reference, each with a fresh law, and requires the spectral radius to stay at or below
1 - margin. If it does not, it lowers the law's ``bandwidth`` geometrically (factor :data:`RETUNE_FACTOR`)
until it does; if even the floor (:data:`FLOOR_RATIO` × the derived bandwidth) fails it raises ConfigError
naming the law, the joint that dominates the growing mode (:func:`dominant_joint`), the radius and the
largest stable setting found.
:func:`check_law` runs the same check on any law factory (your own gains), without retuning.

The margin: by default the slowest mode of the loop must decay by at least a factor e within
:data:`MARGIN_HORIZON` (10) reference durations, |λ| ≤ exp(-T / (10 t_f)), i.e. margin = 1 - exp(-T/(10 t_f))
(T the sample time, t_f the reference's duration): asymptotic stability at a stated rate, loose enough for
the laws that feed the link motion back through a lightly damped spring (the rigid H2/H∞ laws on a
flexible arm), whose usable bandwidth window is narrow (:mod:`flexarm.control.defaults`, step 3).

Adaptive laws: the check linearises the certainty-equivalence loop, the law with its estimates held at
their current values (``law.frozen()``, an optional hook of a law with adaptation, e.g.
:meth:`~flexarm.control.AdaptiveController.frozen`), the standard argument for adaptation slower than the
loop. Held estimates are pure integrators without input: the one-period map has an eigenvalue exactly 1
for each. Those (|λ - 1| ≤ :data:`NEUTRAL_TOLERANCE`, at most as many as the loop's memory states) are
counted as ``estimate_modes`` and left out of the radius the margin applies to; every other one counts.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flexarm.analysis.stability import sampled_stability
from flexarm.errors import ConfigError, DivergenceError

#: Geometric step of the retune (bandwidth ← bandwidth × RETUNE_FACTOR).
RETUNE_FACTOR = 0.6
#: The lowest bandwidth tried, as a fraction of the derived one.
FLOOR_RATIO = 1.0 / 50.0
#: The default margin asks the slowest mode to decay by e within this many reference durations.
MARGIN_HORIZON = 10.0
#: |λ - 1| below which an eigenvalue of a loop with memory counts as a held estimate (neutral).
NEUTRAL_TOLERANCE = 1e-7


def default_instants(reference, sample_time: float, count: int = 3) -> tuple[float, ...]:
    """``count`` instants [s] of the reference: its first sample, then evenly inside (before the end)."""
    d = float(reference.duration)
    inner = [d * (k + 1) / count for k in range(count - 1)]
    return (float(sample_time), *inner)


def default_margin(reference, sample_time: float) -> float:
    """1 - exp(-T/(MARGIN_HORIZON t_f)): the slowest mode decays by a factor e within MARGIN_HORIZON
    reference durations t_f."""
    return -math.expm1(-float(sample_time) / (MARGIN_HORIZON * float(reference.duration)))


@dataclass(frozen=True)
class InstantCheck:
    """One instant of :class:`PreRunReport`: the time [s], the radius the margin applies to, the full
    spectral radius and the number of held-estimate eigenvalues left out."""

    t: float
    radius: float
    full_radius: float
    estimate_modes: int


@dataclass(frozen=True)
class PreRunReport:
    """What :func:`checked_law` / :func:`check_law` found.

    Attributes
    ----------
    law : str
        Registry name (or the factory's label).
    instants : tuple of float
        Where the loop was linearised [s].
    radii : tuple of float
        Spectral radius (estimate modes left out) at each instant, for the setting used.
    margin : float
        Required: radius ≤ 1 - margin.
    bandwidth : float or None
        The bandwidth used [rad/s] (None for :func:`check_law`).
    derived_bandwidth : float or None
        The default construction's bandwidth before any retune [rad/s].
    retuned : bool
        The bandwidth was lowered to pass.
    history : tuple of (bandwidth, worst radius)
        Every setting tried, in order.
    checks : tuple of InstantCheck
        The details of the accepted setting.
    """

    law: str
    instants: tuple[float, ...]
    radii: tuple[float, ...]
    margin: float
    bandwidth: float | None
    derived_bandwidth: float | None
    retuned: bool
    history: tuple[tuple[float | None, float], ...] = ()
    checks: tuple[InstantCheck, ...] = field(default=())

    @property
    def radius(self) -> float:
        """The worst radius over the instants."""
        return max(self.radii)

    @property
    def ok(self) -> bool:
        """True when the worst radius is within the margin: ``radius`` ≤ 1 - ``margin``."""
        return self.radius <= 1.0 - self.margin

    def __str__(self) -> str:
        bw = "-" if self.bandwidth is None else f"{self.bandwidth:.4g} rad/s"
        head = (f"{self.law}: spectral radius {self.radius:.6f} (limit {1 - self.margin:.6f}) at "
                f"t = {', '.join(f'{t:.3g}' for t in self.instants)} s; bandwidth {bw}")
        if self.retuned:
            head += f" (retuned from {self.derived_bandwidth:.4g} rad/s in {len(self.history) - 1} steps)"
        return head


def _radius(st, n: int) -> tuple[float, int]:
    """(radius the margin applies to, number of neutral estimate modes left out) of a SampledStability:
    eigenvalues within NEUTRAL_TOLERANCE of 1, at most as many as the loop's memory states, are left out
    (the frozen estimates of an adaptive law, see the module docstring); every other one counts."""
    lam = np.asarray(st.eigenvalues)
    mag = np.abs(lam)
    neutral = np.abs(lam - 1.0) <= NEUTRAL_TOLERANCE
    if not neutral.any() or neutral.sum() > st.dimension - 4 * n:
        return float(mag.max()), 0
    rest = mag[~neutral]
    return (float(rest.max()) if rest.size else 0.0), int(neutral.sum())


def for_check(law):
    """The law the check linearises: ``law.frozen()`` when the law offers it (an adaptive law with its
    estimates held, see the module docstring), else the law itself."""
    frozen = getattr(law, "frozen", None)
    return frozen() if callable(frozen) else law


def dominant_joint(plant, make_law, reference, *, sample_time: float, steps: int = 200) -> int | None:
    """The joint that dominates the loop's growing mode: two runs of ``steps`` samples from the start of the
    reference are compared, one with a 1e-7 rad offset on every link and motor angle; the joint whose
    motion differs most at the end (link or motor, in rad) carries the eigenvector of the largest
    eigenvalue (its growth dominates the rest).
    None when both runs diverge at once."""
    from flexarm.sim import simulate

    r0 = reference(0.0)
    x0 = plant.state(r0.q, r0.dq, None, r0.dq)
    n = plant.n
    kick = np.zeros_like(x0)
    kick[:n] = kick[2 * n:3 * n] = 1e-7
    duration = min(float(reference.duration), steps * sample_time)
    runs = [simulate(plant, make_law(), reference, sample_time=sample_time, x0=x0 + dx, duration=duration,
                     on_divergence="return") for dx in (0.0, kick)]
    k = min(len(r.t) for r in runs) - 1
    if k < 1:
        return None
    diff = [np.abs(np.asarray(runs[1].q1[k]) - np.asarray(runs[0].q1[k])),
            np.abs(np.asarray(runs[1].q2[k]) - np.asarray(runs[0].q2[k]))]
    d = np.nan_to_num(np.maximum(*diff), nan=np.inf)
    return int(np.argmax(d))


def _evaluate(plant, make_law, reference, sample_time, instants) -> tuple[InstantCheck, ...]:
    out = []
    for t in instants:
        law = for_check(make_law())
        try:
            st = sampled_stability(plant, law, reference, sample_time=sample_time, t=t)
        except DivergenceError:
            out.append(InstantCheck(t, math.inf, math.inf, 0))
            break
        r, estimate_modes = _radius(st, plant.n)
        out.append(InstantCheck(t, r, st.spectral_radius, estimate_modes))
        if not np.isfinite(r) or r >= 1.0 + 1e-9:
            break  # unstable already: the other instants cannot rescue it
    return tuple(out)


def check_law(make_law: Callable[[], object], model, *, sample_time: float, reference, plant=None,
              instants=None, margin: float | None = None, label: str | None = None) -> PreRunReport:
    """The sampled-data check of any law (no retune): ``make_law()`` builds a fresh law each time.

    Parameters
    ----------
    make_law : callable
        () -> a fresh law (your own gains).
    model : FlexibleJointArm
        What the loop is checked against when ``plant`` is not given.
    sample_time : float
        T [s].
    reference : Reference
    plant : FlexibleJointArm or RigidArm, optional
        The plant to check against instead of ``model``.
    instants : sequence of float, optional
        Linearisation instants [s]; default :func:`default_instants` (3).
    margin : float, optional
        Required radius ≤ 1 - margin; default :func:`default_margin`.
    label : str, optional
        Name in the report (default: the law's class name).

    Returns
    -------
    PreRunReport
        ``ok`` tells whether the loop passed; nothing is raised for an unstable loop.
    """
    from flexarm.control._common import check_sample_time

    T = check_sample_time(sample_time)
    target = model if plant is None else plant
    instants = tuple(default_instants(reference, T) if instants is None else instants)
    margin = default_margin(reference, T) if margin is None else float(margin)
    if not 0 <= margin < 1:
        raise ConfigError(f"margin must lie in [0, 1), got {margin!r}")
    checks = _evaluate(target, make_law, reference, T, instants)
    name = label or type(make_law()).__name__
    radii = tuple(c.radius for c in checks)
    return PreRunReport(name, tuple(c.t for c in checks), radii, margin, None, None, False,
                        ((None, max(radii)),), checks)


def checked_law(name: str, model, *, sample_time: float, reference, plant=None, bandwidth: float | None = None,
                instants=None, margin: float | None = None, retune: bool = True):
    """Build the registered law ``name`` by its default construction and check it before the run.

    Parameters
    ----------
    name : str
        Registry name (:func:`flexarm.control.registry.names`).
    model : FlexibleJointArm
        The model the law is designed from (and checked against unless ``plant`` is given).
    sample_time : float
        T [s].
    reference : Reference
    plant : FlexibleJointArm or RigidArm, optional
        The plant to check against (e.g. the truth, when the law gets a mismatched model).
    bandwidth : float, optional
        Start from this bandwidth [rad/s] instead of the derived one.
    instants, margin
        As in :func:`check_law`.
    retune : bool
        Lower the bandwidth when the check fails (default); False raises at once.

    Returns
    -------
    (law, PreRunReport)
        A fresh law built with the accepted setting, and the report.

    Raises
    ------
    ConfigError
        No bandwidth down to the floor passes: the message names the law, the dominant joint, the radius
        and the largest stable setting found (if any). A setting the default construction itself refuses
        (e.g. :func:`~flexarm.control.hinf.kp_rule`'s negative margin) counts as failed; when it refuses
        its own derived setting the retune starts from :func:`flexarm.control.defaults.joint_design`'s.
    """
    from flexarm.control import registry
    from flexarm.control._common import check_sample_time

    spec = registry.get(name)
    T = check_sample_time(sample_time)
    target = model if plant is None else plant
    instants = tuple(default_instants(reference, T) if instants is None else instants)
    margin = default_margin(reference, T) if margin is None else float(margin)
    if not 0 <= margin < 1:
        raise ConfigError(f"margin must lie in [0, 1), got {margin!r}")

    def build(bw):
        return spec.default(model, sample_time=T, reference=reference, bandwidth=bw)

    try:
        first = build(bandwidth)
        design = getattr(first, "default_design", None)
    except ConfigError as exc:  # the design refuses its own derived setting (e.g. kp_rule's negative margin):
        from flexarm.control.defaults import joint_design  # start the retune from the generic design's bandwidth

        if not retune:
            raise
        design = joint_design(model, sample_time=T, reference=reference, bandwidth=bandwidth,
                              flexible_aware=spec.flexible_aware)
        first_error = str(exc)
    else:
        first_error = None
    derived = None if design is None else design.bandwidth
    bw = bandwidth if bandwidth is not None else derived
    floor = None if bw is None else bw * FLOOR_RATIO
    history: list[tuple[float | None, float]] = []
    largest_stable = None
    errors: list[str] = [] if first_error is None else [first_error]
    while True:
        try:
            checks = _evaluate(target, lambda b=bw: build(b), reference, T, instants)
            worst = max(c.radius for c in checks)
        except ConfigError as exc:  # the design itself refuses this setting (e.g. kp_rule's negative margin)
            checks, worst = (), math.inf
            errors.append(str(exc))
        history.append((bw, worst))
        if checks and worst <= 1.0 - margin:
            law = build(bw)
            report = PreRunReport(spec.name, tuple(c.t for c in checks), tuple(c.radius for c in checks), margin,
                                  bw, derived, len(history) > 1, tuple(history), checks)
            return law, report
        if largest_stable is None and checks and worst < 1.0:
            largest_stable = (bw, worst)
        if not retune or bw is None or bw * RETUNE_FACTOR < floor * (1 - 1e-12):
            break
        bw *= RETUNE_FACTOR
    start_bw = history[0][0]
    t_worst = instants[0]
    joint = None
    try:
        bad = next((c for c in _evaluate(target, lambda: build(start_bw), reference, T, instants)
                    if c.radius > 1.0 - margin), None)
        if bad is not None:
            t_worst = bad.t
            joint = dominant_joint(target, lambda: build(start_bw), reference, sample_time=T)
    except ConfigError:
        pass
    names = getattr(model, "arm", model).joint_names
    jname = "-" if joint is None else f"{joint} ({names[joint]!r})"
    tried = ", ".join(f"{b:.4g} rad/s: {r:.6f}" for b, r in history if b is not None)
    stable = ("none" if largest_stable is None else
              f"{largest_stable[0]:.4g} rad/s (radius {largest_stable[1]:.6f}, short of the margin)")
    why = f"; the design refused some settings: {errors[-1]}" if errors else ""
    raise ConfigError(f"law {spec.name!r} ({spec.cls.__name__}) fails the sampled-data check at T = {T * 1e3:.4g} ms "
                      f"(required spectral radius <= {1 - margin:.6f}): radius {history[0][1]:.6f} at the derived "
                      f"setting, dominated by joint {jname} at t = {t_worst:.3g} s; tried {tried}; largest stable "
                      f"setting found: {stable}{why}")


__all__ = ["FLOOR_RATIO", "MARGIN_HORIZON", "NEUTRAL_TOLERANCE", "RETUNE_FACTOR", "InstantCheck", "PreRunReport",
           "check_law", "checked_law", "default_instants", "default_margin", "dominant_joint", "for_check"]
