"""Mismatched models: controllers are built from a *model*, never from the plant's truth.

Parameters that can be perturbed (per joint, or per body for the link inertia):

* ``stiffness`` (Ks), ``rotor_inertia`` (Jm), ``link_damping`` (D), ``motor_damping`` (Dm);
* ``link_inertia``: every inertial parameter of a body scaled by the same factor (mass, first
  moments and inertia together, i.e. a density change: the result stays physically consistent).
* ``mass`` (only in :class:`Bounds`): absolute body masses [kg], applied as a density scaling.

:func:`physical_box` gives the adaptive laws (chapter 5's A5.5 box, and any law adapting the base
parameters) a nominal, an initial estimate and bounds that come from physical arms: per-link scale factors
mapped exactly to [π_b; D], so every sample of the box keeps M positive definite.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from flexarm.errors import ConfigError

PERTURBABLE = ("stiffness", "rotor_inertia", "link_damping", "motor_damping", "link_inertia")


def _scale_link(fj, factors: np.ndarray):
    if np.any(factors <= 0):
        raise ConfigError(f"link_inertia factors must stay > 0, got {factors}")
    arm = fj.arm.with_dynamic_parameters(fj.arm.pi * np.repeat(factors, 10), name=f"{fj.arm.name} (perturbed)")
    return arm


def apply_relative(fj, errors: Mapping[str, np.ndarray | float]):
    """A copy of ``fj`` with each named parameter multiplied by (1 + error) (scalar or per joint)."""
    changes = {}
    for key, err in errors.items():
        if key not in PERTURBABLE:
            raise ConfigError(f"cannot perturb {key!r}; perturbable parameters: {PERTURBABLE}")
        err = np.broadcast_to(np.asarray(err, dtype=float), (fj.n,))
        if not np.all(np.isfinite(err)) or np.any(err <= -1):
            raise ConfigError(f"relative error of {key} must be finite and > -1 (a factor > 0), got {err}")
        if key == "link_inertia":
            changes["arm"] = _scale_link(fj, 1.0 + err)
        else:
            changes[key] = getattr(fj, key) * (1.0 + err)
    return fj.replace(**changes)


def perturbed(fj, relative=0.1, *, seed: int | None = None, only=None):
    """A mismatched model.

    Parameters
    ----------
    fj : FlexibleJointArm
        The true model.
    relative : float or mapping name -> float/(n,)
        Relative errors. With ``seed=None`` they are applied as given (``0.1``: every parameter
        10 % too large; ``{"stiffness": -0.3}``: only Ks 30 % too small). With a seed, each joint's
        error is drawn uniformly in ±relative (reproducible).
    seed : int, optional
        Draw each joint's error uniformly in ±relative with this seed (reproducible); None applies
        ``relative`` as given.
    only : iterable of str, optional
        Restrict a scalar ``relative`` to these parameters (default: all of :data:`PERTURBABLE`).
    """
    if isinstance(relative, Mapping):
        spec = dict(relative)
    else:
        keys = PERTURBABLE if only is None else tuple(only)
        spec = dict.fromkeys(keys, relative)
    if seed is not None:
        rng = np.random.default_rng(seed)
        spec = {k: rng.uniform(-1.0, 1.0, fj.n) * np.abs(np.asarray(v, dtype=float)) for k, v in spec.items()}
    return apply_relative(fj, spec)


@dataclass(frozen=True)
class Bounds:
    """Per-parameter nominal values and half-widths: true value in [nominal - delta, nominal + delta].

    Keys: ``mass`` [kg per body], ``stiffness``, ``rotor_inertia``, ``link_damping``, ``motor_damping``.
    """

    nominal: Mapping[str, tuple]
    delta: Mapping[str, tuple]

    def __post_init__(self):
        for key in self.nominal:
            if key not in (*PERTURBABLE, "mass"):
                raise ConfigError(f"unknown bounded parameter {key!r}")
            nom, dl = np.asarray(self.nominal[key], float), np.asarray(self.delta.get(key, 0.0), float)
            if np.any(dl < 0) or not np.all(np.isfinite(nom)) or not np.all(np.isfinite(dl)):
                raise ConfigError(f"bounds of {key}: delta must be finite and >= 0, got {self.delta.get(key)}")

    def interval(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """The interval (nominal - delta, nominal + delta) of parameter ``key``, per joint."""
        nom, dl = np.asarray(self.nominal[key], float), np.asarray(self.delta.get(key, 0.0), float)
        return nom - dl, nom + dl

    def contains(self, fj) -> dict[str, np.ndarray]:
        """Per parameter and joint: does ``fj`` lie inside the bounds?"""
        out = {}
        for key in self.nominal:
            lo, hi = self.interval(key)
            tol = 1e-12 * np.maximum(np.abs(lo), np.abs(hi))  # on a bound is inside: 1.2 + 0.6 < 1.8 in floats
            val = _body_masses(fj) if key == "mass" else getattr(fj, key)
            out[key] = (val >= lo - tol) & (val <= hi + tol)
        return out

    def sample(self, fj, rng: np.random.Generator):
        """A model drawn uniformly inside the bounds, on the kinematics of ``fj``."""
        changes = {}
        for key in self.nominal:
            lo, hi = self.interval(key)
            draw = rng.uniform(lo, hi)
            if key == "mass":
                changes["arm"] = _scale_link(fj, draw / _body_masses(fj))
            else:
                changes[key] = draw
        return fj.replace(**changes)


def _body_masses(fj) -> np.ndarray:
    return fj.arm.pi[0::10].copy()


# ============================================================================ physically consistent boxes
def _link_atoms(arm, split_inertia: bool) -> tuple[np.ndarray, list[str]]:
    """Columns of full inertial 10-vectors (p, a), one per independent scale factor, and their labels.

    ``split_inertia=False``: one atom per body, its whole 10-vector (a density change).
    ``split_inertia=True``: two per body, the point-mass part (m, m c, m(|c|² I - c cᵀ)) and the
    rotational inertia about the centre of mass I_c (Pinocchio's order m, mc, Ixx Ixy Iyy Ixz Iyz Izz).
    """
    pi = np.asarray(arm.pi, dtype=float)
    bodies = pi.size // 10
    atoms, labels = [], []
    for b in range(bodies):
        block = pi[10 * b:10 * (b + 1)]
        name = arm.joint_names[b] if b < len(arm.joint_names) else f"body {b + 1}"
        if not split_inertia:
            col = np.zeros(pi.size)
            col[10 * b:10 * (b + 1)] = block
            atoms.append(col)
            labels.append(f"{name}: density")
            continue
        m = block[0]
        c = block[1:4] / m if m > 0 else np.zeros(3)
        Sc = m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        sym = np.array([Sc[0, 0], Sc[0, 1], Sc[1, 1], Sc[0, 2], Sc[1, 2], Sc[2, 2]])
        point = np.concatenate([[m], block[1:4], sym])
        rot = np.concatenate([np.zeros(4), block[4:] - sym])
        for part, label in ((point, "mass"), (rot, "inertia")):
            col = np.zeros(pi.size)
            col[10 * b:10 * (b + 1)] = part
            atoms.append(col)
            labels.append(f"{name}: {label}")
    return np.stack(atoms, axis=1), labels


@dataclass(frozen=True)
class PhysicalBox:
    """A parameter box of the link side whose every *scale vector* is a physical arm (see :func:`physical_box`).

    The law's parameter vector is P1 = [π_b; D] (the columns of ``model.link_regressor(..., drop_zero=...)``,
    the layout of :class:`flexarm.observers.LinkModel` and of the chapter 5 laws), and

        π_b(s) = Σ_a s_a K π_a,   D(s_D) = s_D ⊙ D_model,   s_a, s_D in [1 - spread, 1 + spread],

    with π_a the atoms of ``model.arm.pi`` (one per link, or mass and rotational inertia separately) and K
    the base map. P1 is linear in the scales, so ``lower``/``upper`` are the exact componentwise range of
    P1 over the scale box (attained at vertices); the rectangular box [lower, upper] is larger than the
    set of physical arms (its corners mix one link's light value in one component with its heavy value
    in another), which is why an adaptive law also needs ``min_inertia`` on M̂.

    Attributes
    ----------
    names : tuple of str
        Names of the components of P1 (base parameters, then D1..Dn).
    nominal : (r + n,)
        P1 of the model itself (all scales 1): the truth when the model is exact.
    P0 : (r + n,)
        Initial estimate: the physical arm with scales ``scales0`` (a stated, deterministic offset).
    lower, upper : (r + n,)
        Exact componentwise range of P1 over the scale box.
    spread, damping_spread : float
        Relative half-widths of the link scales and of the damping scales.
    scales0 : (a,)
        Link scales of ``P0`` (link damping scales ``damping_scales0``).
    atoms : (r, a)
        K π_a: the contribution of each scale to π_b.
    labels : tuple of str
        What each scale multiplies ("<joint>: density", "... : mass", "... : inertia").
    """

    names: tuple[str, ...]
    nominal: np.ndarray
    P0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    spread: float
    damping_spread: float
    scales0: np.ndarray
    damping_scales0: np.ndarray
    atoms: np.ndarray
    damping: np.ndarray
    labels: tuple[str, ...]

    @property
    def size(self) -> int:
        """The number of components of P1 (base parameters, then link dampings: r + n)."""
        return self.nominal.size

    def parameters(self, scales, damping_scales=None) -> np.ndarray:
        """P1 of the physical arm with link scales ``scales`` (a,) and damping scales (n,) (default 1)."""
        s = np.asarray(scales, dtype=float)
        if s.shape != (self.atoms.shape[1],) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ConfigError(f"scales must be {self.atoms.shape[1]} finite numbers > 0 ({list(self.labels)}), "
                              f"got {scales!r}")
        d = np.ones(self.damping.size) if damping_scales is None else np.asarray(damping_scales, dtype=float)
        if d.shape != self.damping.shape or not np.all(np.isfinite(d)) or np.any(d < 0):
            raise ConfigError(f"damping_scales must be {self.damping.size} finite numbers >= 0, got {damping_scales!r}")
        return np.concatenate([self.atoms @ s, d * self.damping])

    def sample(self, rng: np.random.Generator, size: int = 1) -> np.ndarray:
        """(size, r + n) parameter vectors of physical arms, scales uniform in the box (half of them at
        random vertices, where the box's extremes are)."""
        lo, hi = 1.0 - self.spread, 1.0 + self.spread
        dlo, dhi = 1.0 - self.damping_spread, 1.0 + self.damping_spread
        out = np.empty((int(size), self.size))
        a, n = self.atoms.shape[1], self.damping.size
        for k in range(int(size)):
            if k % 2:
                s = np.where(rng.random(a) < 0.5, lo, hi)
                d = np.where(rng.random(n) < 0.5, dlo, dhi)
            else:
                s, d = rng.uniform(lo, hi, a), rng.uniform(dlo, dhi, n)
            out[k] = self.parameters(s, d)
        return out

    def contains(self, P, *, rtol: float = 1e-9) -> bool:
        """Is P inside [lower, upper] (to round-off)?"""
        P = np.asarray(P, dtype=float)
        tol = rtol * np.maximum(1.0, np.maximum(np.abs(self.lower), np.abs(self.upper)))
        return bool(P.shape == self.lower.shape and np.all(P >= self.lower - tol) and np.all(P <= self.upper + tol))


def physical_box(model, spread: float = 0.3, *, damping_spread=None, offset: float = 0.5,
                 split_inertia: bool = False, drop_zero: bool = True) -> PhysicalBox:
    """Physically consistent nominal, initial estimate and bounds of the link parameters P1 = [π_b; D].

    Every link's inertial parameters are scaled by one factor s_j in [1 - spread, 1 + spread] (a density
    change: mass, first moments and inertia together, so each link's pseudo-inertia stays positive
    definite), or with ``split_inertia`` its mass (with its first moment and the point-mass part of the
    inertia) and its rotational inertia about the centre of mass by two factors; each joint's link damping
    by a factor in [1 - damping_spread, 1 + damping_spread]. The vector the chapter 5 adaptive law adapts
    (A5.5, (5.5.10)) is linear in these scales (π_b = K π), so

    * ``lower``/``upper`` are the exact componentwise range over the scale box (A5.5's known bounds): the
      true parameters of any arm in the box lie inside, in particular the model's (all scales 1);
    * every *sample* of the scale box (:meth:`PhysicalBox.sample`) is a physical arm, so M is positive
      definite at every configuration and :func:`flexarm.observers.robust_bounds` can bound ρ0..ρ3 of
      (5.5.6) over physical truths instead of rejecting the indefinite corners of a box of independent
      base parameters;
    * ``P0`` is a physical arm offset from the model by ``offset`` × spread, alternately up and down link
      by link (scales 1 + offset·spread, 1 - offset·spread, ...; the dampings the same way), so an
      adaptive law starts wrong in a known, reproducible way.

    The rectangular box itself is larger than the set of physical arms; a projection onto it alone does
    not keep M̂ positive definite, which is why the laws also bound λmin(M̂) (``min_inertia``: the
    lightest physical arm of the box has M scaled by at least 1 - spread, so (1 - spread) λmin(M_model) is
    a physical floor).

    Parameters
    ----------
    model : FlexibleJointArm
        Nominal model: its arm's inertial parameters (``arm.pi``, per body, about the joint frames) and
        link dampings.
    spread : float in (0, 1)
        Relative half-width of the link scales (default 0.3: ±30 %).
    damping_spread : float in [0, 1), optional
        Relative half-width of the damping scales (default ``spread``). A zero model damping gives a
        zero-width component.
    offset : float in [0, 1]
        P0's scales are 1 ± offset·spread (0: P0 = nominal).
    split_inertia : bool
        Scale mass and rotational inertia separately (two factors per link).
    drop_zero : bool
        Base parameters without the URDF's structural zeros (the chapter 5 laws' layout,
        ``model.link_regressor(..., drop_zero=True)``); False for the full base set.

    Returns
    -------
    PhysicalBox
    """
    sp = float(spread)
    if not (np.isfinite(sp) and 0.0 < sp < 1.0):
        raise ConfigError(f"spread must be in (0, 1) (relative half-width of each link's scale), got {spread!r}")
    dsp = sp if damping_spread is None else float(damping_spread)
    if not (np.isfinite(dsp) and 0.0 <= dsp < 1.0):
        raise ConfigError(f"damping_spread must be in [0, 1), got {damping_spread!r}")
    off = float(offset)
    if not (np.isfinite(off) and 0.0 <= off <= 1.0):
        raise ConfigError(f"offset must be in [0, 1] (a fraction of the spread), got {offset!r}")
    arm = model.arm
    base = arm.base_parameters(drop_zero=drop_zero)
    atoms_full, labels = _link_atoms(arm, bool(split_inertia))
    if base.dropped.size:
        leak = np.abs(atoms_full[base.dropped]).max(initial=0.0)
        if leak > 1e-9 * max(np.abs(arm.pi).max(), 1e-300):
            raise ConfigError("split_inertia: a link's mass and inertia parts are non-zero at a parameter the base "
                              "set treats as structurally zero (drop_zero); use split_inertia=False or "
                              "drop_zero=False")
    atoms = base.K @ atoms_full
    damping = np.asarray(model.link_damping, dtype=float).copy()
    lo, hi = 1.0 - sp, 1.0 + sp
    lower = np.concatenate([np.minimum(lo * atoms, hi * atoms).sum(axis=1), (1.0 - dsp) * damping])
    upper = np.concatenate([np.maximum(lo * atoms, hi * atoms).sum(axis=1), (1.0 + dsp) * damping])
    sign = np.where(np.arange(atoms.shape[1]) % 2 == 0, 1.0, -1.0)
    dsign = np.where(np.arange(damping.size) % 2 == 0, 1.0, -1.0)
    names = tuple(base.names) + tuple(f"D{i}" for i in range(1, model.n + 1))
    box = PhysicalBox(names=names, nominal=np.concatenate([atoms.sum(axis=1), damping]), P0=np.zeros(0),
                      lower=lower, upper=upper, spread=sp, damping_spread=dsp, scales0=1.0 + off * sp * sign,
                      damping_scales0=1.0 + off * dsp * dsign, atoms=atoms, damping=damping, labels=tuple(labels))
    return dataclasses.replace(box, P0=box.parameters(box.scales0, box.damping_scales0))
