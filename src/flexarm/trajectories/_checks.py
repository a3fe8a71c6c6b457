"""Argument validation shared by the trajectory constructors (every failure is a ConfigError)."""

from __future__ import annotations

import numpy as np

from flexarm.errors import ConfigError


def _numeric(name: str, value) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be numeric, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return arr


def finite_array(name: str, value, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a finite float64 array of the given shape (``None`` entries match any length)."""
    arr = _numeric(name, value)
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise ConfigError(f"{name} must have shape {want}, got shape {arr.shape}: {value!r}")
    return arr


def vector(name: str, value, n: int) -> np.ndarray:
    """A finite scalar (broadcast to ``(n,)``) or a finite ``(n,)`` vector."""
    arr = _numeric(name, value)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}: {value!r}")
    return arr


def positive(name: str, value, *, allow_zero: bool = False) -> float:
    """A finite scalar > 0 (or >= 0 with ``allow_zero``)."""
    x = float(finite_array(name, value, ()))
    if x < 0 or (x == 0 and not allow_zero):
        raise ConfigError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return x


def durations(name: str, value, m: int, *, allow_zero: bool = False) -> np.ndarray:
    """A scalar (broadcast) or ``(m,)`` vector of durations [s], each > 0 (or >= 0)."""
    arr = vector(name, value, m)
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ConfigError(f"{name}[{i}] must be {'>= 0' if allow_zero else '> 0'} s, got {arr[i]!r}")
    return arr


def count(name: str, value) -> int:
    """An integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def choice(name: str, value, allowed: tuple):
    """One of ``allowed``."""
    if value not in allowed:
        raise ConfigError(f"{name} must be one of {allowed}, got {value!r}")
    return value
