"""The record of one closed-loop run: time series, metrics, save/load, plots.

Samples k = 0..T-1 at t_k = k·T_s: ``x[k]`` is the plant state at t_k, ``u[k]`` the torque applied
(zero-order hold) on [t_k, t_k+1), ``ref_*[k]`` the reference at t_k, ``y[signal][k]`` what the
sensors delivered at t_k, ``internals[name][k]`` what the law logged at t_k.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexarm.errors import ConfigError

FORMAT_VERSION = 1
#: Keys of the reference arrays: q1d and its first four derivatives.
REF_KEYS = ("q", "dq", "ddq", "d3q", "d4q")


@dataclass
class Result:
    """Time series of one run (see module docstring); ``meta`` holds settings and status."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    ref: dict[str, np.ndarray]
    y: dict[str, np.ndarray] = field(default_factory=dict)
    internals: dict[str, np.ndarray] = field(default_factory=dict)
    ee: np.ndarray | None = None       # actual end-point position (T, 3)
    ee_ref: np.ndarray | None = None   # desired end-point position (T, 3)
    meta: dict = field(default_factory=dict)

    # ----------------------------------------------------------------- views
    @property
    def n(self) -> int:
        return self.u.shape[1]

    @property
    def q1(self) -> np.ndarray:
        return self.x[:, : self.n]

    @property
    def v1(self) -> np.ndarray:
        return self.x[:, self.n: 2 * self.n]

    @property
    def q2(self) -> np.ndarray:
        return self.x[:, 2 * self.n: 3 * self.n]

    @property
    def v2(self) -> np.ndarray:
        return self.x[:, 3 * self.n:]

    @property
    def link_error(self) -> np.ndarray:
        """e = q1 - q1d (T, n) [rad]."""
        return self.q1 - self.ref["q"]

    @property
    def status(self) -> str:
        return self.meta.get("status", "ok")

    def window(self, t_from: float = -np.inf, t_to: float = np.inf) -> np.ndarray:
        """Boolean mask of the samples with t_from <= t <= t_to."""
        return (self.t >= t_from - 1e-12) & (self.t <= t_to + 1e-12)

    # ----------------------------------------------------------------- metrics
    def metrics(self, t_from: float = -np.inf, t_to: float = np.inf) -> dict:
        """Flat dict of figures of merit over a time window (default: the whole run).

        Keys: ``max_link_error_deg``, ``rms_link_error_deg`` (per-joint lists), ``max_cartesian_error_m``,
        ``max_abs_u`` (per joint, N m), ``rms_du`` (RMS sample-to-sample torque change, per joint, N m),
        ``max_deflection_deg`` (max |q1 - q2|), and, where the law logged estimates ``q1_hat``/``v1_hat``
        (else where an observer's ``observer.q1_hat``/``observer.v1_hat`` were logged),
        ``max_observer_q1_error_deg`` and ``max_observer_v1_error``. Also ``status`` and ``duration``.
        """
        m = self.window(t_from, t_to)
        if not m.any():
            raise ConfigError(f"no samples in the window [{t_from}, {t_to}]")
        e = np.degrees(self.link_error[m])
        u = self.u[m]
        du = np.diff(u, axis=0) if len(u) > 1 else np.zeros((1, self.n))
        out = {
            "status": self.status,
            "duration": float(self.t[m][-1] - self.t[m][0]),
            "max_link_error_deg": np.abs(e).max(axis=0).tolist(),
            "rms_link_error_deg": np.sqrt(np.mean(e**2, axis=0)).tolist(),
            "max_abs_u": np.abs(u).max(axis=0).tolist(),
            "rms_du": np.sqrt(np.mean(du**2, axis=0)).tolist(),
            "max_deflection_deg": np.degrees(np.abs(self.q1[m] - self.q2[m]).max(axis=0)).tolist(),
        }
        if self.ee is not None and self.ee_ref is not None:
            out["max_cartesian_error_m"] = float(np.linalg.norm(self.ee[m] - self.ee_ref[m], axis=1).max())
        # estimates logged by the law itself, else those of an observer run beside it (simulate(observer=...))
        q1_hat = next((k for k in ("q1_hat", "observer.q1_hat") if k in self.internals), None)
        v1_hat = next((k for k in ("v1_hat", "observer.v1_hat") if k in self.internals), None)
        if q1_hat is not None:
            out["max_observer_q1_error_deg"] = np.degrees(
                np.abs(self.internals[q1_hat][m] - self.q1[m]).max(axis=0)).tolist()
        if v1_hat is not None:
            out["max_observer_v1_error"] = np.abs(self.internals[v1_hat][m] - self.v1[m]).max(axis=0).tolist()
        return out

    # ----------------------------------------------------------------- files
    def save(self, path: str | os.PathLike) -> Path:
        """Write one ``.npz`` file atomically (temp file + rename) with a format version and SHA-256."""
        path = Path(path)
        arrays = {"t": self.t, "x": self.x, "u": self.u}
        arrays.update({f"ref.{k}": v for k, v in self.ref.items()})
        arrays.update({f"y.{k}": v for k, v in self.y.items()})
        arrays.update({f"internals.{k}": np.asarray(v) for k, v in self.internals.items()})
        if self.ee is not None:
            arrays["ee"] = self.ee
        if self.ee_ref is not None:
            arrays["ee_ref"] = self.ee_ref
        digest = _digest(arrays)
        header = {"format": "flexarm.Result", "version": FORMAT_VERSION, "sha256": digest,
                  "meta": _jsonable(self.meta)}
        buf = io.BytesIO()
        np.savez_compressed(buf, __header__=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8), **arrays)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(buf.getvalue())
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)  # mkstemp creates 0600; a saved result is an ordinary readable file
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Result:
        """Read a file written by :meth:`save`, checking format, version and integrity."""
        try:
            with np.load(path, allow_pickle=False) as f:
                data = {k: f[k] for k in f.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
            raise ConfigError(f"{path}: not a readable flexarm Result file, or corrupted ({exc})") from None
        if "__header__" not in data:
            raise ConfigError(f"{path}: not a flexarm Result file (no header)")
        header = json.loads(data.pop("__header__").tobytes().decode())
        if header.get("format") != "flexarm.Result" or header.get("version") != FORMAT_VERSION:
            raise ConfigError(f"{path}: format {header.get('format')!r} version {header.get('version')!r} "
                              f"is not flexarm.Result version {FORMAT_VERSION}")
        if _digest(data) != header.get("sha256"):
            raise ConfigError(f"{path}: integrity check failed (SHA-256 mismatch): the file is corrupted")
        pick = lambda prefix: {k[len(prefix):]: v for k, v in data.items() if k.startswith(prefix)}  # noqa: E731
        return cls(t=data["t"], x=data["x"], u=data["u"], ref=pick("ref."), y=pick("y."),
                   internals=pick("internals."), ee=data.get("ee"), ee_ref=data.get("ee_ref"), meta=header["meta"])

    # ----------------------------------------------------------------- plots
    def plot(self, path: str | os.PathLike | None = None):
        """The thesis-style figure set: link errors, torques, deflections, path and logged internals.

        Returns the matplotlib Figure; writes it to ``path`` (PNG/PDF/SVG by suffix) when given.
        """
        from flexarm.viz.figures import result_figure

        fig = result_figure(self)
        if path is not None:
            fig.savefig(path, dpi=110, bbox_inches="tight")
        return fig


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        arr = np.ascontiguousarray(arrays[key])
        h.update(key.encode())
        h.update(str(arr.dtype).encode())
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)

