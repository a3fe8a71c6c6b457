"""Sensing between the plant and the laws: noise, bias, encoder quantisation, delay, differentiation
and streaming low-pass filters (thesis 5.6-5.7).

Signals: ``q1``, ``v1`` (link), ``q2``, ``v2`` (motor, at link level), ``a2`` (motor acceleration,
computed as in 5.7 by the backward difference of the *measured* motor velocity,
q̈_mc(k) = (q̇_m(k) - q̇_m(k-1)) / T, then optionally filtered).

Order of operations per sample: true value -> quantisation (positions) -> + bias + white noise ->
low-pass filter -> delay (whole samples). ``a2`` is differentiated from the delivered ``v2`` before
its own filter.

Noise on the motor velocity is specified at link level (on q̇2); ``motor_side=True`` in
:class:`Sensors` interprets the ``v2`` noise standard deviation as motor-shaft velocity noise
(q̇_m = G_r q̇2, so the link-level std is std / G_r). The thesis (5.7) says "the motor velocities are
measured with white noise of standard deviation 0.1" without saying which: both are offered.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.signal

from flexarm.errors import ConfigError
from flexarm.signals import SIGNALS


def _numbers(value, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number or a vector of numbers, got {value!r}") from None


@dataclass(frozen=True)
class LowPass:
    """Butterworth low-pass of ``order`` with cut-off ``cutoff`` as a fraction of Nyquist (5.7: 3, 0.3)."""

    order: int = 3
    cutoff: float = 0.3

    def __post_init__(self):
        if int(self.order) != self.order or self.order < 1:
            raise ConfigError(f"LowPass order must be a positive integer, got {self.order}")
        if not 0 < self.cutoff < 1:
            raise ConfigError(f"LowPass cutoff is a fraction of Nyquist in (0, 1), got {self.cutoff}")

    def sos(self) -> np.ndarray:
        """The digital Butterworth filter as second-order sections (order/2 rounded up, 6) (scipy's ``sos``)."""
        return scipy.signal.butter(self.order, self.cutoff, output="sos")


@dataclass(frozen=True)
class Sensors:
    """What the sensors do to each signal. All mappings are keyed by signal name.

    Attributes
    ----------
    noise : {signal: std}
        White Gaussian noise standard deviation (scalar or (n,)), in the signal's units.
    bias : {signal: value}
        Constant offset (scalar or (n,)).
    motor_encoder_counts : int, optional
        Counts per motor revolution; q2 is quantised to 2π / (counts · G_r) (needs gear ratios).
    link_encoder_counts : int, optional
        Counts per link revolution; q1 quantised to 2π / counts.
    delay : int
        Whole samples of measurement delay (all signals).
    filters : {signal: LowPass}
        Streaming low-pass filters (scipy.signal sosfilt with kept state), e.g. ``{"a2": LowPass()}``.
    motor_side : bool
        Interpret ``noise["v2"]`` as motor-shaft velocity noise (see module docstring).
    seed : int
        Seed of the noise generator (runs are reproducible).
    """

    noise: Mapping[str, float | np.ndarray] = field(default_factory=dict)
    bias: Mapping[str, float | np.ndarray] = field(default_factory=dict)
    motor_encoder_counts: int | None = None
    link_encoder_counts: int | None = None
    delay: int = 0
    filters: Mapping[str, LowPass] = field(default_factory=dict)
    motor_side: bool = False
    seed: int = 0

    def __post_init__(self):
        for label, mapping in (("noise", self.noise), ("bias", self.bias), ("filters", self.filters)):
            for key in mapping:
                if key not in SIGNALS:
                    raise ConfigError(f"{label} names unknown signal {key!r}; signals: {sorted(SIGNALS)}")
        for key, std in self.noise.items():
            std = _numbers(std, f"noise[{key!r}]")
            if not np.all(np.isfinite(std)) or np.any(std < 0):
                raise ConfigError(f"noise[{key!r}] must be finite and >= 0, got {std}")
        for key, b in self.bias.items():
            if not np.all(np.isfinite(_numbers(b, f"bias[{key!r}]"))):
                raise ConfigError(f"bias[{key!r}] must be finite, got {b}")
        for label, counts in (("motor_encoder_counts", self.motor_encoder_counts),
                              ("link_encoder_counts", self.link_encoder_counts)):
            if counts is not None and (int(counts) != counts or counts < 1):
                raise ConfigError(f"{label} must be a positive integer, got {counts}")
        if int(self.delay) != self.delay or self.delay < 0:
            raise ConfigError(f"delay is a whole number of samples >= 0, got {self.delay}")

    def start(self, plant, sample_time: float) -> SensorChain:
        """A fresh, stateful sensor chain for one run."""
        return SensorChain(self, plant, sample_time)


def computed_acceleration(v2: np.ndarray, v2_prev: np.ndarray | None, T: float) -> np.ndarray:
    """The computed motor acceleration a2 of (5.7), the backward difference (v2(t_k) - v2(t_{k-1})) / T
    [rad/s²] of the motor velocity [rad/s] at the sample period T [s]; zeros at the first sample
    (``v2_prev`` None). Rows (n,) or whole runs (N, n) alike: the sensor chain (from the measured v2)
    and the simulator's ideal sensors (from the plant state) both call it."""
    return np.zeros_like(v2) if v2_prev is None else (v2 - v2_prev) / T


def _readonly(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def _per_joint(label: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape not in ((), (n,)):
        raise ConfigError(f"{label} must be a scalar or ({n},) for this {n}-joint plant, got shape {arr.shape}")
    return np.broadcast_to(arr, (n,)).copy()


class SensorChain:
    """Running state of :class:`Sensors` during one simulation."""

    def __init__(self, spec: Sensors, plant, sample_time: float):
        n = plant.n
        self.spec, self.T, self.n = spec, sample_time, n
        self.rng = np.random.default_rng(spec.seed)
        self.std = {k: _per_joint(f"noise[{k!r}]", v, n) for k, v in spec.noise.items()}
        if spec.motor_side and "v2" in self.std:
            if plant.gear_ratio is None:
                raise ConfigError("motor_side noise needs the plant's gear_ratio")
            self.std["v2"] = self.std["v2"] / plant.gear_ratio
        self.bias = {k: _per_joint(f"bias[{k!r}]", v, n) for k, v in spec.bias.items()}
        self.q2_step = None
        if spec.motor_encoder_counts:
            if plant.gear_ratio is None:
                raise ConfigError("motor_encoder_counts needs the plant's gear_ratio")
            self.q2_step = 2 * np.pi / (spec.motor_encoder_counts * plant.gear_ratio)
        self.q1_step = 2 * np.pi / spec.link_encoder_counts if spec.link_encoder_counts else None
        self.filters = {}
        for key, lp in spec.filters.items():
            sos = lp.sos()
            self.filters[key] = [sos, None]
        self.prev_v2: np.ndarray | None = None
        self.pipe: deque = deque()
        #: signals that bias, noise or a filter change (the others pass through untouched)
        self._touched = frozenset(self.bias) | frozenset(self.std) | frozenset(self.filters)
        #: no noise, bias, quantisation, filter or delay: every signal is the plant's own (a2 by (5.7))
        self.ideal = not self._touched and self.q1_step is None and self.q2_step is None and spec.delay == 0

    def _filter(self, key: str, value: np.ndarray) -> np.ndarray:
        entry = self.filters.get(key)
        if entry is None:
            return value
        sos, zi = entry
        if zi is None:  # start at rest at the first value (no start-up transient)
            zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * value[None, None, :]
        out, entry[1] = scipy.signal.sosfilt(sos, value[None, :], axis=0, zi=zi)
        return out[0]

    def _corrupt(self, key: str, value: np.ndarray) -> np.ndarray:
        if key in self.bias:
            value = value + self.bias[key]
        if key in self.std:
            value = value + self.std[key] * self.rng.standard_normal(self.n)
        return self._filter(key, value)

    def measure(self, q1, v1, q2, v2) -> dict[str, np.ndarray]:
        """All signals for this sample (after delay), each a read-only (n,) array."""
        if self.q1_step is not None:
            q1 = np.round(q1 / self.q1_step) * self.q1_step
        if self.q2_step is not None:
            q2 = np.round(q2 / self.q2_step) * self.q2_step
        touched = self._touched
        if touched:
            y = {"q1": self._corrupt("q1", q1) if "q1" in touched else q1,
                 "v1": self._corrupt("v1", v1) if "v1" in touched else v1,
                 "q2": self._corrupt("q2", q2) if "q2" in touched else q2,
                 "v2": self._corrupt("v2", v2) if "v2" in touched else v2}
        else:
            y = {"q1": q1, "v1": v1, "q2": q2, "v2": v2}
        a2 = computed_acceleration(y["v2"], self.prev_v2, self.T)  # (5.7)
        self.prev_v2 = y["v2"]
        y["a2"] = self._corrupt("a2", a2) if "a2" in touched else a2
        y = {s: _readonly(v) for s, v in y.items()}  # the readers cannot alter the chain's memory or the plant
        self.pipe.append(y)
        if len(self.pipe) > self.spec.delay + 1:
            self.pipe.popleft()
        return self.pipe[0]

    # --- memory as one vector (for the sampled-data stability check)
    def memory(self) -> np.ndarray:
        parts = [np.zeros(self.n) if self.prev_v2 is None else self.prev_v2]
        parts += [entry[1].ravel() for entry in self.filters.values() if entry[1] is not None]
        parts += [y[s] for y in self.pipe for s in ("q1", "v1", "q2", "v2", "a2")]
        return np.concatenate(parts)

    def set_memory(self, z: np.ndarray) -> None:
        n, i = self.n, 0
        self.prev_v2, i = z[:n].copy(), n
        for entry in self.filters.values():
            if entry[1] is not None:
                size = entry[1].size
                entry[1] = z[i:i + size].reshape(entry[1].shape).copy()
                i += size
        for y in self.pipe:
            for s in ("q1", "v1", "q2", "v2", "a2"):
                y[s] = _readonly(z[i:i + n].copy())
                i += n
