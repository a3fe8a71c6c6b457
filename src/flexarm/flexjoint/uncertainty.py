"""Mismatched models: controllers are built from a *model*, never from the plant's truth.

Parameters that can be perturbed (per joint, or per body for the link inertia):

* ``stiffness`` (Ks), ``rotor_inertia`` (Jm), ``link_damping`` (D), ``motor_damping`` (Dm);
* ``link_inertia``: every inertial parameter of a body scaled by the same factor (mass, first
  moments and inertia together, i.e. a density change: the result stays physically consistent).
* ``mass`` (only in :class:`Bounds`): absolute body masses [kg], applied as a density scaling.
"""

from __future__ import annotations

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
    relative : float or mapping name -> float/(n,)
        Relative errors. With ``seed=None`` they are applied as given (``0.1``: every parameter
        10 % too large; ``{"stiffness": -0.3}``: only Ks 30 % too small). With a seed, each joint's
        error is drawn uniformly in ±relative (reproducible).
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
