"""Excitation design: periodic finite Fourier series per joint (Swevers, Ganseman, Tükel, De Schutter and
Van Brussel, "Optimal robot excitation and identification", IEEE T-RA 13(5), 1997), optimised for the
condition number of the stacked base regressor within the arm's position, velocity and effort limits.

Trajectory of joint j (ω_f = 2π f_f the base pulsation, H harmonics):

    q_j(t) = q0_j + Σ_{l=1..H} [ a_jl / (l ω_f) sin(l ω_f t) - b_jl / (l ω_f) cos(l ω_f t) ]

so q̇_j = Σ_l a_jl cos(l ω_f t) + b_jl sin(l ω_f t), and the k-th derivative of each harmonic is
(l ω_f)^k times the harmonic shifted by k π/2: all four derivatives the laws need are analytic. The series
is periodic with period 1 / f_f; a data set over whole periods lets the estimators average periods.

Design criterion, on W = [Y_b(q(t_1), q̇(t_1), q̈(t_1)); ...; Y_b(q(t_M), ...)], the base regressor of
:meth:`flexarm.RigidArm.base_parameters` (r columns) stacked over M instants of one period:

* ``criterion="condition"`` (default): minimise the condition number κ(W) = σ_max(W) / σ_min(W);
* ``criterion="d_optimal"``: maximise the D-criterion log det(WᵀW / M) (the information matrix per
  instant, so that the figure does not grow with M; Swevers et al.'s alternative to κ), i.e. minimise
  -log det(WᵀW / M) / r. Unlike κ it rewards amplitude: the design uses the limits fully.

Limits
(evaluated on a fine grid over a period, ``check_limits``): |q - q_mid| within ``margin`` of the half range,
|q̇| <= margin × the URDF velocity limit, |τ| <= margin × the URDF effort limit with τ the rigid-limit
motor torque (M + Jm) q̈ + C q̇ + G + (D + Dm) q̇ (:meth:`RigidArm.inverse_dynamics`, plus Jm q̈ + Dm q̇ when
a flexible plant is given). Limits that are missing, zero or infinite in the URDF are not imposed.

Self-collision: where the arm has collision geometry, the signed distance between the convex hulls of every
pair of non-adjacent links (:meth:`flexarm.RigidArm.self_collision_distance`; parent-child links and links
rigidly attached touch by construction and are excluded) must stay >= ``collision_margin`` (default
``COLLISION_MARGIN``) at ``COLLISION_POINTS`` instants per period of the highest harmonic. Distance
queries cost about 1 ms per configuration, so they enter the feasibility step only, not the criterion: the
optimised series is shrunk towards the centre of the ranges, on the joints between the two links of the
closest pair only, until the margin holds (a pair already closer than the margin at the centre is held to its
distance there, and the design says so). Where the arm has no
collision geometry no margin is applied, and :class:`ExcitationDesign` says so (``collision_note``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError
from flexarm.trajectories import TrajectoryReference
from flexarm.trajectories.base import sample_times

#: Default number of harmonics per joint (Swevers et al. use 5).
HARMONICS = 5
#: Default base frequency [Hz] (a 5 s period; 5 harmonics reach 1 Hz, far below any joint mode).
BASE_FREQUENCY = 0.2
#: Default fraction of every limit the design may use.
MARGIN = 0.8
#: Regressor instants per period in the criterion.
CRITERION_SAMPLES = 60
#: Grid points per period of the highest harmonic on which the limits are checked.
CHECK_POINTS = 40
#: Grid points per period of the highest harmonic on which the final design is scaled into the limits.
FINE_POINTS = 200
#: Relative safety below every limit for the peaks between the fine grid's points.
GRID_SAFETY = 1e-3
#: Default self-collision margin [m] between the collision hulls of non-adjacent links.
COLLISION_MARGIN = 0.02
#: Instants per period of the highest harmonic at which the self-collision margin is checked (a coarse grid:
#: each instant is one distance query of every pair).
COLLISION_POINTS = 16
#: Allowance [m] below the centre distance of a pair held to it (the distance solver's round-off: the same
#: configuration computed twice may differ by that much).
CENTRE_TOLERANCE = 1e-6
#: Design criteria.
CRITERIA = ("condition", "d_optimal")


class FourierExcitation(TrajectoryReference):
    """A periodic finite Fourier series per joint (see the module docstring): a flexarm reference.

    Parameters
    ----------
    q0 : (n,)
        Offsets q0_j [rad].
    a, b : (n, H)
        Velocity amplitudes a_jl, b_jl [rad/s] of the sine-cosine pairs.
    base_frequency : float
        f_f [Hz].
    periods : float
        Duration in periods (``duration = periods / f_f``).

    Notes
    -----
    Unlike the rest-to-rest references of :mod:`flexarm.trajectories` this one is periodic at all t (it
    does not hold its end values): start a run on it with ``x0`` on the reference (the simulator's default).
    """

    def __init__(self, q0, a, b, base_frequency: float, periods: float = 1.0):
        self.q0 = np.array(q0, dtype=float)
        self.a = np.array(a, dtype=float)
        self.b = np.array(b, dtype=float)
        if self.q0.ndim != 1 or self.a.shape != self.b.shape or self.a.shape[:1] != self.q0.shape or self.a.ndim != 2:
            raise ConfigError(f"FourierExcitation: q0 (n,), a and b (n, H) expected, got {self.q0.shape}, "
                              f"{self.a.shape}, {self.b.shape}")
        for name, value in (("q0", self.q0), ("a", self.a), ("b", self.b)):
            if not np.all(np.isfinite(value)):
                raise ConfigError(f"FourierExcitation: {name} must be finite")
        if not (np.isfinite(base_frequency) and base_frequency > 0):
            raise ConfigError(f"base_frequency must be a finite frequency > 0 [Hz], got {base_frequency!r}")
        if not (np.isfinite(periods) and periods > 0):
            raise ConfigError(f"periods must be finite and > 0, got {periods!r}")
        self.n, self.harmonics = self.a.shape
        self.base_frequency = float(base_frequency)
        self.periods = float(periods)
        self.duration = self.periods / self.base_frequency
        w = 2 * np.pi * self.base_frequency * np.arange(1, self.harmonics + 1)
        self._w = w
        self._S = self.a / w  # position coefficient of sin(l ω_f t)
        self._C = -self.b / w  # position coefficient of cos(l ω_f t)

    @property
    def period(self) -> float:
        """1 / f_f [s]."""
        return 1.0 / self.base_frequency

    @property
    def bandwidth(self) -> float:
        """Highest harmonic H f_f [Hz]."""
        return self.harmonics * self.base_frequency

    def with_periods(self, periods: float) -> FourierExcitation:
        """The same series over another number of periods."""
        return FourierExcitation(self.q0, self.a, self.b, self.base_frequency, periods)

    def sample(self, ts) -> dict[str, np.ndarray]:
        """q, q̇, q̈, q⁽³⁾, q⁽⁴⁾ at the times ``ts`` (T,), each (T, n): d^k/dt^k of every harmonic is
        (l ω_f)^k [S sin(l ω_f t + k π/2) + C cos(l ω_f t + k π/2)]."""
        ts = sample_times(ts)
        phase = ts[:, None] * self._w[None, :]
        s, c = np.sin(phase), np.cos(phase)
        # sin(x + kπ/2), cos(x + kπ/2) for k = 0..4
        shifted = ((s, c), (c, -s), (-s, -c), (-c, s), (s, c))
        out = {}
        for k, key in enumerate(("q", "dq", "ddq", "d3q", "d4q")):
            sk, ck = shifted[k]
            wk = self._w ** k
            out[key] = sk @ (self._S * wk).T + ck @ (self._C * wk).T
        out["q"] = out["q"] + self.q0
        return out

    def __repr__(self) -> str:
        return (f"FourierExcitation(n={self.n}, harmonics={self.harmonics}, base_frequency={self.base_frequency:g} Hz, "
                f"periods={self.periods:g})")


@dataclass(frozen=True)
class Limits:
    """The limits an excitation must respect (``margin`` already applied), per joint; NaN = not imposed."""

    q_low: np.ndarray
    q_high: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def limits(arm: RigidArm, margin: float = MARGIN) -> Limits:
    """The arm's URDF limits shrunk by ``margin``: positions towards the middle of their range, velocity and
    effort scaled by it. Missing, empty, zero or infinite limits are NaN (not imposed); an unbounded joint
    keeps ±π about its neutral as its position range."""
    if not (0 < margin <= 1):
        raise ConfigError(f"margin must be in (0, 1], got {margin!r}")
    lo, hi = arm.position_limits
    bounded = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    mid = np.where(bounded, 0.5 * (lo + hi), arm.neutral())
    half = np.where(bounded, 0.5 * (hi - lo), np.pi)
    vel = np.array(arm.model.velocityLimit, dtype=float)[: arm.n]
    eff = np.array(arm.model.effortLimit, dtype=float)[: arm.n]
    vel = np.where(np.isfinite(vel) & (vel > 0), margin * vel, np.nan)
    eff = np.where(np.isfinite(eff) & (eff > 0) & (eff < 1e6), margin * eff, np.nan)
    return Limits(mid - margin * half, mid + margin * half, vel, eff)


def motor_torques(arm: RigidArm, samples: dict, plant=None) -> np.ndarray:
    """Rigid-limit motor torque along sampled motion (T, n) [N m]: τ = M q̈ + C q̇ + G + D q̇ (RNEA), plus
    Jm q̈ + Dm q̇ of the plant's drives when ``plant`` is given."""
    q, v, a = samples["q"], samples["dq"], samples["ddq"]
    tau = np.array([arm.inverse_dynamics(q[k], v[k], a[k]) for k in range(len(q))])
    if plant is not None:
        tau += plant.rotor_inertia * a + plant.motor_damping * v
    return tau


def check_limits(ref: FourierExcitation, arm: RigidArm, *, plant=None, margin: float = 1.0,
                 points: int | None = None, collision: bool = True,
                 collision_points: int | None = None) -> dict:
    """Largest use of every limit over one period, per joint (1 = at the limit ``margin`` × URDF; NaN where
    the URDF has none), and the smallest self-collision distance.

    Parameters
    ----------
    ref : FourierExcitation
        The series (one period is checked: it is periodic).
    arm : RigidArm
        URDF limits, dynamics and collision geometry.
    plant : FlexibleJointArm, optional
        Adds Jm q̈ + Dm q̇ of its drives to the torque.
    margin : float
        Fraction of every URDF limit the use is relative to.
    points : int, optional
        Instants of the grid over one period for the joint limits (default ``CHECK_POINTS`` × H).
    collision : bool
        Also query the self-collision distance (needs the arm's collision geometry; about 1 ms per instant).
    collision_points : int, optional
        Instants over one period for the distance (default ``COLLISION_POINTS`` × H).

    Returns
    -------
    dict
        ``position``: max (q - q_mid) / (q_high - q_mid) over the period (both sides), ``velocity``: max |q̇| /
        limit, ``effort``: max |τ| / limit (τ of :func:`motor_torques`), each (n,). With ``collision``:
        ``min_distance`` (float [m], the smallest signed hull distance of non-adjacent links over the grid;
        NaN when the arm has no collision geometry, with a warning), ``closest_pair`` ((link, link) or None).
    """
    lim = limits(arm, margin)
    points = points or CHECK_POINTS * ref.harmonics
    s = ref.sample(np.linspace(0.0, ref.period, points, endpoint=False))
    use = _use(lim, s, motor_torques(arm, s, plant))
    if collision:
        use["min_distance"], use["closest_pair"] = min_self_distance(ref, arm, collision_points)
    return use


def min_self_distance(ref: FourierExcitation, arm: RigidArm, points: int | None = None) -> tuple:
    """The smallest self-collision distance along one period of a series.

    Parameters
    ----------
    ref : FourierExcitation
        The series.
    arm : RigidArm
        Its collision geometry (:meth:`flexarm.RigidArm.self_collision_distance`).
    points : int, optional
        Instants of the grid over one period (default ``COLLISION_POINTS`` × H).

    Returns
    -------
    tuple
        (smallest signed distance [m] between the collision hulls of non-adjacent links, (link, link)
        attaining it); (NaN, None), with the warning of :meth:`flexarm.RigidArm.self_collision_distance`, when the
        arm has no collision geometry to check.
    """
    points = points or COLLISION_POINTS * ref.harmonics
    q = ref.sample(np.linspace(0.0, ref.period, points, endpoint=False))["q"]
    d = arm.self_collision_distance(q)
    if d is None:
        return float("nan"), None
    k = int(np.argmin(d.minimum))
    return float(d.minimum[k]), d.pair[k]


def _use(lim: Limits, s: dict, tau: np.ndarray) -> dict[str, np.ndarray]:
    mid = 0.5 * (lim.q_low + lim.q_high)
    half = 0.5 * (lim.q_high - lim.q_low)
    return {"position": np.max(np.abs(s["q"] - mid), axis=0) / half,
            "velocity": np.max(np.abs(s["dq"]), axis=0) / lim.velocity,
            "effort": np.max(np.abs(tau), axis=0) / lim.effort}


def regressor_matrix(arm: RigidArm, samples: dict, base=None) -> np.ndarray:
    """The stacked base regressor W (T n, r) of sampled motion (rows joint-major within each instant)."""
    base = base or arm.base_parameters()
    q, v, a = samples["q"], samples["dq"], samples["ddq"]
    return np.vstack([base.reduce(arm.regressor(q[k], v[k], a[k])) for k in range(len(q))])


def condition_number(ref: FourierExcitation, arm: RigidArm, samples: int = CRITERION_SAMPLES) -> float:
    """κ(W) of the stacked base regressor over ``samples`` instants of one period."""
    s = ref.sample(np.linspace(0.0, ref.period, samples, endpoint=False))
    return float(np.linalg.cond(regressor_matrix(arm, s)))


def log_det(ref: FourierExcitation, arm: RigidArm, samples: int = CRITERION_SAMPLES) -> float:
    """The D-criterion log det(WᵀW / M) of the stacked base regressor W over M = ``samples`` instants of one
    period (natural log; -inf when W is rank deficient)."""
    s = ref.sample(np.linspace(0.0, ref.period, samples, endpoint=False))
    return _log_det(regressor_matrix(arm, s), samples)


def _log_det(W: np.ndarray, samples: int) -> float:
    sign, value = np.linalg.slogdet(W.T @ W / samples)
    return float(value) if sign > 0 else -np.inf


@dataclass(frozen=True)
class ExcitationDesign:
    """What :func:`design_excitation` found.

    Attributes
    ----------
    reference : FourierExcitation
        The optimised series (``periods`` as asked).
    condition : float
        κ(W) of the optimised series.
    initial_condition : float
        κ(W) of the best random start (scaled to the limits the same way) before optimisation.
    limit_use : dict
        :func:`check_limits` of the result against the URDF limits (margin 1): every entry <= ``margin``;
        ``min_distance`` >= ``collision_margin`` when one was applied.
    evaluations : int
        Criterion evaluations spent.
    criterion : str
        ``"condition"`` or ``"d_optimal"``.
    log_det : float
        log det(WᵀW / M) of the optimised series (:func:`log_det`).
    initial_log_det : float
        The same of the best random start.
    collision_margin : float or None
        The self-collision margin applied [m]; None when none was (see ``collision_note``).
    collision_note : str
        What was done about self-collision: the smallest distance on the check grid and its pair, or why no
        margin was applied.
    """

    reference: FourierExcitation
    condition: float
    initial_condition: float
    limit_use: dict
    evaluations: int
    criterion: str = "condition"
    log_det: float = float("nan")
    initial_log_det: float = float("nan")
    collision_margin: float | None = None
    collision_note: str = ""


def random_excitation(arm: RigidArm, *, harmonics: int = HARMONICS, base_frequency: float = BASE_FREQUENCY,
                      periods: float = 1.0, margin: float = MARGIN, seed: int = 0, plant=None,
                      collision_margin: float | None = None) -> FourierExcitation:
    """A Fourier series with random (standard normal) coefficients, scaled to the limits as the design does:
    the baseline a design must beat.

    ``collision_margin`` [m] (default None: no self-collision check, unlike :func:`design_excitation`) shrinks
    it as the design does until the collision hulls of non-adjacent links keep that distance (pass the
    design's margin for a like-for-like baseline)."""
    problem = _Problem(arm, plant, harmonics, base_frequency, margin, CRITERION_SAMPLES,
                       collision_margin=_collision_margin(arm, collision_margin, "random_excitation")[0])
    x = np.random.default_rng(seed).standard_normal(problem.size)
    return problem.reference(problem.feasible(x), periods)


def _collision_margin(arm: RigidArm, collision_margin, who: str) -> tuple[float | None, str]:
    """(margin to apply [m] or None, note) for ``collision_margin`` = "auto", None or a distance [m]."""
    if collision_margin is None:
        return None, "no self-collision margin applied (collision_margin=None)"
    auto = isinstance(collision_margin, str)
    if auto and collision_margin != "auto":
        raise ConfigError(f"{who}: collision_margin must be 'auto', None or a distance [m], got {collision_margin!r}")
    if not auto and not (np.isfinite(collision_margin) and collision_margin >= 0):
        raise ConfigError(f"{who}: collision_margin must be a finite distance >= 0 [m], got {collision_margin!r}")
    if not arm.self_collision_pairs:
        why = arm.self_collision_notice
        if not auto:
            raise ConfigError(f"{who}: collision_margin={collision_margin!r} asked, but {why}")
        return None, f"no self-collision margin applied: {why}"
    return (COLLISION_MARGIN if auto else float(collision_margin)), ""


def design_excitation(arm: RigidArm, *, plant=None, harmonics: int = HARMONICS,
                      base_frequency: float = BASE_FREQUENCY, periods: float = 1.0, margin: float = MARGIN,
                      starts: int = 4, iterations: int = 30, criterion_samples: int = CRITERION_SAMPLES,
                      seed: int = 0, criterion: str = "condition",
                      collision_margin: float | str | None = "auto") -> ExcitationDesign:
    """Optimise a Fourier excitation for the condition number (or the D-criterion) of the stacked base regressor.

    Method: ``starts`` random coefficient sets (standard normal), each scaled into the limits; the best is
    refined by L-BFGS-B (finite-difference gradients, at most ``iterations`` iterations) on J(s(x) x) + a
    quadratic penalty on the effort use above 1, where s(x) scales the coefficients so that the position and
    velocity limits are met exactly (both are linear in the coefficients) and J = log κ(W)
    (``"condition"``) or -log det(WᵀW / M) / r (``"d_optimal"``). The result is finally shrunk, if needed,
    until every limit holds on the fine check grid and the self-collision margin on the coarse one (module
    docstring); of the refined series and the best start, the one with the better criterion after that
    step is returned.

    Parameters
    ----------
    arm : RigidArm
        Kinematics, inertial parameters (the prior design model), URDF limits and collision geometry.
    plant : FlexibleJointArm, optional
        Adds Jm q̈ + Dm q̇ to the effort check (the motors carry their rotors too).
    harmonics, base_frequency : int, float
        H and f_f [Hz] (bandwidth H f_f).
    periods : float
        Duration of the returned reference in periods.
    margin : float
        Fraction of every limit that may be used, in (0, 1].
    starts, iterations, criterion_samples, seed :
        Random starts, optimiser iterations, instants per period M in the criterion, RNG seed.
    criterion : {"condition", "d_optimal"}
        Minimise κ(W) or maximise log det(WᵀW / M).
    collision_margin : "auto", float or None
        Smallest signed distance [m] allowed between the collision hulls of non-adjacent links, checked at
        ``COLLISION_POINTS`` instants per period of the highest harmonic. ``"auto"`` (default):
        ``COLLISION_MARGIN`` where the arm has collision geometry, else none (said in
        ``collision_note``); None: no check. A distance on an arm without collision geometry is a ConfigError.
        A pair already closer than the margin at the centre of the ranges (the series' offset q0) is held to
        its distance there instead (said in ``collision_note``).

    Returns
    -------
    ExcitationDesign

    Raises
    ------
    ConfigError
        When no scaled series meets the effort limits (and the self-collision margin).
    """
    if int(harmonics) != harmonics or harmonics < 1:
        raise ConfigError(f"harmonics must be an integer >= 1, got {harmonics!r}")
    if int(starts) != starts or starts < 1:
        raise ConfigError(f"starts must be an integer >= 1, got {starts!r}")
    if criterion not in CRITERIA:
        raise ConfigError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    cmargin, note = _collision_margin(arm, collision_margin, "design_excitation")
    problem = _Problem(arm, plant, int(harmonics), base_frequency, margin, criterion_samples,
                       criterion=criterion, collision_margin=cmargin)
    rng = np.random.default_rng(seed)
    best = None
    for _ in range(int(starts)):
        x = rng.standard_normal(problem.size)
        value = problem.objective(x)
        if best is None or value < best[0]:
            best = (value, x)
    x0 = best[1] / np.linalg.norm(best[1])
    start = problem.reference(problem.feasible(x0))
    res = scipy.optimize.minimize(problem.objective, x0, method="L-BFGS-B",
                                  options={"maxiter": int(iterations), "eps": 1e-6})
    ref = problem.reference(problem.feasible(res.x)) if res.fun < best[0] else start
    if ref is not start and problem.value(start) < problem.value(ref):  # the feasibility step undid the gain
        ref = start
    ref = ref.with_periods(periods)
    use = check_limits(ref, arm, plant=plant, collision=cmargin is not None)
    if cmargin is not None:
        note = (f"self-collision margin {cmargin:g} m kept at {COLLISION_POINTS * ref.harmonics} instants per "
                f"period: smallest distance {use['min_distance']:.4g} m between {use['closest_pair'][0]} and "
                f"{use['closest_pair'][1]}")
        close = problem.close_at_centre()
        if close:
            note += ("; closer than the margin already at the centre of the ranges, so held to their distance "
                     f"there: {', '.join(close)}")
    return ExcitationDesign(ref, condition_number(ref, arm, criterion_samples),
                            condition_number(start, arm, criterion_samples), use, problem.evaluations,
                            criterion, log_det(ref, arm, criterion_samples), log_det(start, arm, criterion_samples),
                            cmargin, note)


class _Problem:
    """The design problem: coefficient vector x (2 n H) = (a, b) flattened."""

    def __init__(self, arm, plant, harmonics, base_frequency, margin, samples, *, criterion="condition",
                 collision_margin=None):
        if not (np.isfinite(base_frequency) and base_frequency > 0):
            raise ConfigError(f"base_frequency must be a finite frequency > 0 [Hz], got {base_frequency!r}")
        self.arm, self.plant, self.H, self.f = arm, plant, harmonics, float(base_frequency)
        self.n, self.margin = arm.n, margin
        self.criterion, self.collision_margin = criterion, collision_margin
        self.lim = limits(arm, margin)
        self.size = 2 * self.n * self.H
        self.base = arm.base_parameters()
        self.samples = samples
        self.ts = np.linspace(0.0, 1.0 / self.f, samples, endpoint=False)
        self.ts_check = np.linspace(0.0, 1.0 / self.f, CHECK_POINTS * self.H, endpoint=False)
        self.mid = 0.5 * (self.lim.q_low + self.lim.q_high)
        self.evaluations = 0
        self._thresholds = None

    def reference(self, x, periods=1.0) -> FourierExcitation:
        a, b = x.reshape(2, self.n, self.H)
        return FourierExcitation(self.mid, a, b, self.f, periods)

    def _linear_scale(self, x, ts=None) -> float:
        """Largest s such that s x meets the position and velocity limits on the check grid."""
        s = self.reference(x).sample(self.ts_check if ts is None else ts)
        half = 0.5 * (self.lim.q_high - self.lim.q_low)
        ratios = [np.max(np.abs(s["q"] - self.mid), axis=0) / half]
        if np.any(np.isfinite(self.lim.velocity)):
            ratios.append(np.max(np.abs(s["dq"]), axis=0) / self.lim.velocity)
        worst = np.nanmax(np.concatenate(ratios))
        return 1.0 / worst if worst > 0 else 1.0

    def _criterion(self, W) -> float:
        """log κ(W) or -log det(WᵀW / M) / r: smaller is better."""
        if self.criterion == "condition":
            sv = np.linalg.svd(W, compute_uv=False)
            return float(np.log(sv[0] / max(sv[-1], 1e-300)))
        value = _log_det(W, self.samples)
        return -value / W.shape[1] if np.isfinite(value) else 1e3

    def value(self, ref: FourierExcitation) -> float:
        """The criterion of a series (no scaling, no penalty)."""
        return self._criterion(regressor_matrix(self.arm, ref.sample(self.ts), self.base))

    def objective(self, x) -> float:
        self.evaluations += 1
        x = x * self._linear_scale(x)
        s = self.reference(x).sample(self.ts)
        value = self._criterion(regressor_matrix(self.arm, s, self.base))
        if np.any(np.isfinite(self.lim.effort)):
            excess = np.nanmax(np.max(np.abs(motor_torques(self.arm, s, self.plant)), axis=0) / self.lim.effort) - 1
            if excess > 0:
                value += 100.0 * excess**2
        return float(value)

    def feasible(self, x) -> np.ndarray:
        """x scaled to meet every limit: position and velocity on a grid of :data:`FINE_POINTS` per period of the
        highest harmonic, less :data:`GRID_SAFETY` for the peaks between grid points (a relative error below
        (π / FINE_POINTS)² / 2 ≈ 1.2e-4); the self-collision margin (when one is set) by :meth:`_clear`, then
        effort by shrinking steps (both only shrink the series towards the centre, so the position and velocity
        limits keep holding)."""
        fine = np.linspace(0.0, 1.0 / self.f, FINE_POINTS * self.H, endpoint=False)
        x = x * self._linear_scale(x, fine) * (1.0 - GRID_SAFETY)
        for _ in range(3):
            x = self._clear(x)
            x = self._effort(x)
            if self.collision_margin is None or (self._distances(x) - self.thresholds()).min() >= 0:
                return x
        raise ConfigError(f"design_excitation: the self-collision margin {self.collision_margin:g} m and the effort "
                          f"limits of {self.arm.name} could not both be met")

    def _effort(self, x) -> np.ndarray:
        for _ in range(60):
            use = check_limits(self.reference(x), self.arm, plant=self.plant, margin=self.margin,
                               points=FINE_POINTS * self.H, collision=False)
            if not np.any(np.nan_to_num(use["effort"]) > 1.0):
                return x
            x = x * min(0.95, 1.0 / np.nanmax(use["effort"]) ** 0.5)
        raise ConfigError(f"design_excitation: no scaled excitation meets the effort limits of {self.arm.name} "
                          "(is the arm's gravity load above its effort limits?)")

    def _distances(self, x) -> np.ndarray:
        """(P, K) self-collision distances [m] on the coarse grid of ``COLLISION_POINTS`` × H instants."""
        ts = np.linspace(0.0, 1.0 / self.f, COLLISION_POINTS * self.H, endpoint=False)
        return self.arm.self_collision_distance(self.reference(x).sample(ts)["q"]).distances

    def thresholds(self) -> np.ndarray:
        """Per checked pair, the smallest distance allowed [m]: the margin, or the pair's distance at the centre
        of the ranges where that is smaller (such a pair must not come closer than it is there, less
        ``CENTRE_TOLERANCE``; listed by :meth:`close_at_centre`)."""
        if self._thresholds is None:
            centre = self.arm.self_collision_distance(self.mid).distances[0]
            self._thresholds = np.minimum(self.collision_margin, centre - CENTRE_TOLERANCE)
        return self._thresholds

    def close_at_centre(self) -> list[str]:
        """'link a-link b (d m)' of the pairs already closer than the margin at the centre of the ranges."""
        t = self.thresholds()
        return [f"{a}-{b} ({d:.3g} m)" for (a, b), d in zip(self.arm.self_collision_pairs, t, strict=True)
                if d < self.collision_margin]

    def _clear(self, x) -> np.ndarray:
        """x with the self-collision margin met on the coarse grid: while some pair of links comes closer than
        its threshold (:meth:`thresholds`), the coefficients of the joints between those two links (the only
        ones that move them relative to each other) are scaled by the largest factor in [0, 1] found by
        bisection (10 halvings, keeping the last factor verified) at which that pair keeps it. Factor 0 holds
        those joints at the centre, where the pair's distance is its centre distance, >= its threshold."""
        if self.collision_margin is None:
            return x
        pairs, t = self.arm.self_collision_pairs, self.thresholds()
        x = x.reshape(2, self.n, self.H).copy()
        for _ in range(4 * len(pairs)):
            short = (self._distances(x.ravel()) - t).min(axis=0)
            if short.min() >= 0:
                return x.ravel()
            k = int(np.argmin(short))
            joints = self.arm.joints_between(*pairs[k])
            lo, hi = 0.0, 1.0
            base = x.copy()
            for _ in range(10):
                s = 0.5 * (lo + hi)
                trial = base.copy()
                trial[:, joints] *= s
                if self._distances(trial.ravel())[:, k].min() >= t[k]:
                    lo = s
                else:
                    hi = s
            x = base
            x[:, joints] *= lo
        if (self._distances(x.ravel()) - t).min() >= 0:
            return x.ravel()
        raise ConfigError(f"design_excitation: could not meet the self-collision margin "
                          f"{self.collision_margin:g} m of {self.arm.name}")
