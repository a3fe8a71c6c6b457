"""The robust sliding observer of thesis section 5.5.1, (5.5.1)-(5.5.8).

    x̂̇1 = Γ1 x̃1 + Λ1 sgn(x̃1) + x̂2
    x̂̇2 = Γ2 x̃1 + Λ2 sgn(x̃1) + β̂(x1, x̂2) + M̂⁻¹θ + t                                         (5.5.1)

β̂, M̂ are built from the model's (nominal, A5.5) link parameters; Λ2 as in (5.4.7) with M̂, Ĉ, D̂. The
mismatch of the true and the modelled link accelerations, Δβ = f(x1, x2, θ) - f̂(x1, x2, θ) with
f = M⁻¹(θ - C(x1, x2)x2 - G - D x2 - Ks x1), is bounded (A5.5, P4) by

    ‖Δβ‖ ≤ ρ3‖x2‖² + ρ2‖x2‖ + ρ1‖Ks x1 - θ‖ + ρ0,

and on the sliding surface ‖x2‖ ≤ ‖x̂2‖ + λ1 (Remark 5.4.1, λ1 = ‖(λ11..λ1n)‖), which gives (5.5.6):

    ζ(x̂2, x1, θ) = ρ3‖x̂2‖² + (ρ2 + 2ρ3λ1)‖x̂2‖ + ρ1‖Ks x1 - θ‖ + ρ0 + ρ2λ1 + ρ3λ1².

(The print ends with "+ λ1²"; expanding ρ3(‖x̂2‖ + λ1)² gives ρ3λ1².)

Choices where the thesis leaves a quantity undefined:

* ρ0..ρ3 are never given numerically. :func:`robust_bounds` computes them for a parameter box
  [lower, upper] (A5.5) by sampling: configurations (default: along the reference the observer will
  see), true parameter vectors at the box's vertices and inside it (only those with M positive
  definite, the physically possible ones), and the model the observer uses; each ρ is the largest
  value of its term seen (ρ3 over unit velocity directions, since the Coriolis term is homogeneous of
  degree 2), times a safety factor. Offline, so explicit inverses are fine there.
* t of (5.5.7), ζ x̃2/‖x̃2‖, uses x̃2 = x2 - x̂2, which cannot be measured (and the print's
  "‖x̃2‖ ≥ 0" means > 0). On the sliding surface the equivalent value of the switching term equals x̃2
  (Remark 5.4.1), so the measurable surrogate w = Λ1 sat(x̃1/φ) (x̃1 = q1c - x̂1, the boundary-layer
  injection of :class:`~flexarm.observers.sliding.SlidingObserver`) replaces x̃2, and the unit vector
  is smoothed by a boundary layer δ:

      t = ζ w / (‖w‖ + δ),   δ = ``t_layer`` · ζ · τ_b (default t_layer = 3).

  Far from 0 this is the thesis's ζ x̃2/‖x̃2‖; near 0 it is the linear correction w/(t_layer τ_b),
  three times slower than the x̃1 boundary layer (1/τ_b) that produces w, so the surrogate stays
  quasi-steady. Without a layer t is a second discontinuous switch driven by a lagged surrogate and
  chatters at the sample rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexarm.errors import ConfigError
from flexarm.observers.sliding import LinkModel, SlidingObserver


@dataclass(frozen=True)
class RobustBounds:
    """ρ0..ρ3 of (5.5.6) for a parameter box (see :func:`robust_bounds`)."""

    rho0: float
    rho1: float
    rho2: float
    rho3: float
    samples: int
    rejected: int

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(ρ0, ρ1, ρ2, ρ3), the form :class:`RobustSlidingObserver`'s ``rho`` takes."""
        return (self.rho0, self.rho1, self.rho2, self.rho3)


def parameter_box(model, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """Validate a box [lower, upper] of link parameters P1 = [π_b; D] for ``model``."""
    size = LinkModel(model).size
    lo, hi = (np.asarray(b, dtype=float) for b in (lower, upper))
    for label, b in (("lower", lo), ("upper", hi)):
        if b.shape != (size,) or not np.all(np.isfinite(b)):
            raise ConfigError(f"bounds {label} has shape {b.shape}, expected ({size},) (one per link parameter "
                              f"{list(LinkModel(model).names)}), all finite")
    if np.any(lo > hi):
        i = int(np.flatnonzero(lo > hi)[0])
        raise ConfigError(f"bounds lower[{i}] = {lo[i]} exceeds upper[{i}] = {hi[i]}")
    return lo, hi


def robust_bounds(model, lower, upper, *, P_model=None, configurations=None, samples: int = 64,
                  seed: int = 0, safety: float = 1.2, velocity_directions: int = 8,
                  min_inertia=None, truths=None) -> RobustBounds:
    """ρ0..ρ3 of the Δβ bound in (5.5.6) over the box [lower, upper] by sampling.

    Parameters
    ----------
    model : FlexibleJointArm
        Kinematics, Ks (known, A5.3).
    lower, upper : (r + n,)
        Box of P1 = [π_b; D] that contains the truth (A5.5).
    P_model : (r + n,), optional
        The parameters of the observer's model M̂, Ĉ, Ĝ, D̂; default: sample it from the box too
        (an observer that follows the adaptive estimate).
    configurations : (N, n), optional
        Link configurations to bound over (default: 16 random ones, drawn with ``seed``).
    samples : int
        Number of parameter vectors (vertices and interior points) drawn.
    seed : int
        Seed of the random generator that draws the parameter vectors, the default configurations and
        the velocity directions (the same seed gives the same bounds).
    safety : float
        Factor (>= 1) applied to every sampled maximum.
    velocity_directions : int
        Number of random unit velocity directions e (n,) over which ρ3 is taken, as the largest
        ‖M̂⁻¹Ĉ(q, e)e - M⁻¹C(q, e)e‖ (the Coriolis term is homogeneous of degree 2 in the velocity).
    min_inertia : float, optional
        Physically possible truths only: samples with λmin(M) below this [kg m²] are rejected (5.7's
        "0.4 I < M" plays this role; a box of independent base parameters contains nearly singular M,
        e.g. P1 P2 ≈ P3² on the SCARA, whose M⁻¹ would make the ρ's meaningless). Default: half the
        smallest λmin(M) of the box's centre over the configurations.
    truths : (N, r + n), optional
        The parameter vectors to bound over (truths, and estimates when ``P_model`` is None), each inside
        the box, instead of drawing them from the rectangular box: e.g.
        :meth:`flexarm.flexjoint.uncertainty.PhysicalBox.sample`, physical arms only, whose M is positive
        definite everywhere (a box of independent base parameters has indefinite corners).
    """
    lo, hi = parameter_box(model, lower, upper)
    rng = np.random.default_rng(seed)
    n = model.n
    if configurations is None:
        configurations = np.array([model.arm.random_configuration(rng) for _ in range(16)])
    qs = np.atleast_2d(np.asarray(configurations, dtype=float))
    truth, est = LinkModel(model), LinkModel(model)
    fixed = P_model is not None
    if fixed:
        est.set(P_model)
    if min_inertia is None:
        centre = LinkModel(model, 0.5 * (lo + hi))
        min_inertia = 0.5 * centre.check_positive(qs)
    rho = np.zeros(4)
    used = rejected = 0
    dirs = rng.standard_normal((velocity_directions, n))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)

    pool = None
    if truths is not None:
        pool = np.atleast_2d(np.asarray(truths, dtype=float))
        if pool.shape[1:] != lo.shape or not np.all(np.isfinite(pool)) or pool.shape[0] == 0:
            raise ConfigError(f"truths must be a finite (N, {lo.size}) array, got shape {pool.shape}")
        tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
        if np.any(pool < lo - tol) or np.any(pool > hi + tol):
            raise ConfigError("truths must lie inside the bounds [lower, upper]")
        samples = max(samples, pool.shape[0])

    def draw():
        if pool is not None:
            return pool[rng.integers(pool.shape[0])]
        if rng.random() < 0.5:  # a vertex
            return np.where(rng.random(lo.size) < 0.5, lo, hi)
        return rng.uniform(lo, hi)

    for _ in range(samples):
        truth.set(draw())
        if not fixed:
            est.set(draw())
        for q in qs:
            M, Mh = truth.mass(q), est.mass(q)
            if np.linalg.eigvalsh(M).min() < min_inertia or np.linalg.eigvalsh(Mh).min() <= 0:
                rejected += 1
                continue
            Mi, Mhi = np.linalg.inv(M), np.linalg.inv(Mh)
            used += 1
            rho[1] = max(rho[1], np.linalg.norm(Mhi - Mi, 2))
            rho[2] = max(rho[2], np.linalg.norm(Mhi * est.D - Mi * truth.D, 2))
            rho[0] = max(rho[0], np.linalg.norm(Mhi @ est.gravity(q) - Mi @ truth.gravity(q)))
            for e in dirs:
                c, ch = truth.coriolis(q, e) @ e, est.coriolis(q, e) @ e
                rho[3] = max(rho[3], np.linalg.norm(Mhi @ ch - Mi @ c))
    if used == 0:
        raise ConfigError("no sampled parameter vector of the box gives a positive definite M: check the bounds")
    rho = safety * rho
    return RobustBounds(*map(float, rho), samples=used, rejected=rejected)


class RobustSlidingObserver(SlidingObserver):
    """Robust sliding observer (5.5.1) with ζ of (5.5.6) and the compensation t of (5.5.7).

    Parameters are those of :class:`~flexarm.observers.sliding.SlidingObserver` plus

    rho : RobustBounds or (ρ0, ρ1, ρ2, ρ3)
        Bounds of (5.5.6) (e.g. from :func:`robust_bounds`); all >= 0.
    t_layer : float
        Boundary layer of the unit vector in t, in units of ζ τ_b (module docstring); > 0.
    """

    def __init__(self, model, Q=30.0, lambda1=(0.01, 0.1), gamma1=200.0, gamma2=100.0, *, rho=(0.0, 0.0, 0.0, 0.0),
                 t_layer: float = 3.0, **options):
        super().__init__(model, Q, lambda1, gamma1, gamma2, **options)
        vals = np.asarray(rho.as_tuple() if isinstance(rho, RobustBounds) else rho, dtype=float)
        if vals.shape != (4,) or not np.all(np.isfinite(vals)) or np.any(vals < 0):
            raise ConfigError(f"rho must be 4 finite numbers >= 0 (ρ0, ρ1, ρ2, ρ3), got {rho!r}")
        self.rho = vals
        self._no_rho = not np.any(vals)
        if not (np.isfinite(t_layer) and t_layer > 0):
            raise ConfigError(f"t_layer must be finite and > 0, got {t_layer!r}")
        if self.layer_time == 0.0:
            raise ConfigError("the robust observer needs layer_time > 0 (its compensation uses the layer's surrogate)")
        self.t_layer = float(t_layer)
        self.lam = float(np.linalg.norm(self.L1))
        self.last_zeta = 0.0

    def zeta(self, x2h, x1, theta) -> float:
        """ζ(x̂2, x1, θ) of (5.5.6) (with ρ3λ1² for the print's λ1²)."""
        r0, r1, r2, r3 = (float(r) for r in self.rho)
        v, lam = math.sqrt(float((x2h * x2h).sum())), self.lam  # numpy's pairwise sums (the compiled kernel's)
        f = self.Ks * x1 - theta
        fn = math.sqrt(float((f * f).sum()))
        return r3 * v * v + (r2 + 2 * r3 * lam) * v + r1 * fn + r0 + r2 * lam + r3 * lam * lam

    def extra_acceleration(self, x1, x2h, theta, w):
        """t of (5.5.7) with the surrogate w for x̃2 and a boundary layer (module docstring)."""
        if self._no_rho:
            return None
        z = self.zeta(x2h, x1, theta)
        self.last_zeta = z
        if z == 0.0:
            return None
        delta = self.t_layer * z * self.layer_time
        return z * w / (math.sqrt(float((w * w).sum())) + delta)

    def set_parameters(self, P) -> None:
        """Use other link parameters in β̂, M̂ (e.g. the adaptive estimate)."""
        self.links.set(P)


SlidingObserver._COMPILED_EXTRAS.add(RobustSlidingObserver.extra_acceleration)
