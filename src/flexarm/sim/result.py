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
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexarm._io import atomic_write
from flexarm.errors import ConfigError

#: Version 2: the SHA-256 also covers the header's metadata (version 1 files are refused).
FORMAT_VERSION = 2
#: Default largest total uncompressed size a Result archive may declare [bytes] (``Result.load(max_bytes=)``).
MAX_RESULT_BYTES = 512 * 2**20
#: Most archive members a Result file may have; most bytes of one .npy header.
MAX_MEMBERS = 10_000
MAX_NPY_HEADER = 10_000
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
        """Number of joints n."""
        return self.u.shape[1]

    @property
    def q1(self) -> np.ndarray:
        """Link positions q1 (N, n) [rad], one row per sample."""
        return self.x[:, : self.n]

    @property
    def v1(self) -> np.ndarray:
        """Link velocities v1 = q̇1 (N, n) [rad/s]."""
        return self.x[:, self.n: 2 * self.n]

    @property
    def q2(self) -> np.ndarray:
        """Motor positions at link level q2 = q_m / G_r (N, n) [rad]."""
        return self.x[:, 2 * self.n: 3 * self.n]

    @property
    def v2(self) -> np.ndarray:
        """Motor velocities at link level v2 = q̇2 (N, n) [rad/s]."""
        return self.x[:, 3 * self.n:]

    @property
    def link_error(self) -> np.ndarray:
        """e = q1 - q1d (T, n) [rad]."""
        return self.q1 - self.ref["q"]

    @property
    def status(self) -> str:
        """How the run ended: "ok", "diverged", "interrupted" or "error" (``meta["status"]``)."""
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
        meta = _jsonable(self.meta)
        header = {"format": "flexarm.Result", "version": FORMAT_VERSION, "sha256": _digest(arrays, meta),
                  "meta": meta}
        buf = io.BytesIO()
        np.savez_compressed(buf, __header__=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8), **arrays)
        return atomic_write(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | os.PathLike, *, max_bytes: int | None = None) -> Result:
        """Read a file written by :meth:`save`, checking format, version, integrity and layout.

        Parameters
        ----------
        path : path
            A ``.npz`` file written by :meth:`save`.
        max_bytes : int, optional
            Largest total uncompressed size the archive may declare [bytes] (default
            :data:`MAX_RESULT_BYTES`); checked before anything is inflated, so a small "zip bomb"
            cannot expand in memory.

        Raises
        ------
        ConfigError
            Not a zip/npz, corrupted (CRC, deflate, SHA-256 of the arrays and of the header's metadata:
            an edited status or robot is refused), an unknown format or version, a malformed header or
            one missing a key, a declared size beyond ``max_bytes`` or beyond what a member holds, an
            object or structured array, a missing array, or arrays whose lengths disagree.
        """
        limit = MAX_RESULT_BYTES if max_bytes is None else int(max_bytes)
        data = _read_archive(path, limit)
        header = _header(path, data.pop("__header__", None))
        if _digest(data, header["meta"]) != header["sha256"]:
            raise ConfigError(f"{path}: integrity check failed (SHA-256 mismatch): the file is corrupted or was "
                              "edited (the digest covers every array and the header's metadata)")
        _check_layout(path, data)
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

    #: The notebook renderer, installed by :mod:`flexarm.viz.notebook` when it is imported (``import flexarm``
    #: does): the simulator layer does not import the viewer layer above it.
    html_renderer = None

    def _repr_html_(self) -> str | None:
        """Notebook display: a compact metrics table (the scene too with
        ``flexarm.viz.notebook_display(result_scene=True)``; see :mod:`flexarm.viz.notebook`); None (the
        plain repr) when the viewer layer is not loaded."""
        render = type(self).html_renderer
        return None if render is None else render(self)


def _digest(arrays: dict[str, np.ndarray], meta) -> str:
    """SHA-256 over every array (name, dtype, shape, bytes) and the canonical JSON of the metadata."""
    h = hashlib.sha256()
    for key in sorted(arrays):
        arr = np.ascontiguousarray(arrays[key])
        h.update(key.encode())
        h.update(str(arr.dtype).encode())
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    h.update(b"__meta__")
    h.update(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()


def _read_archive(path, limit: int) -> dict[str, np.ndarray]:
    """The arrays of an npz, refusing it by its declared sizes before inflating anything."""
    corrupted = lambda exc: ConfigError(  # noqa: E731
        f"{path}: not a readable flexarm Result file, or corrupted ({type(exc).__name__}: {exc})")
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise corrupted(exc) from None
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_MEMBERS:
            raise ConfigError(f"{path}: {len(infos)} archive members, more than a Result holds (at most "
                              f"{MAX_MEMBERS})")
        declared = sum(info.file_size for info in infos)
        if declared > limit:
            raise ConfigError(f"{path}: the archive declares {declared} bytes uncompressed, more than max_bytes = "
                              f"{limit}; refused before inflating (pass a larger max_bytes if the file is yours)")
        data = {}
        for info in infos:
            if not info.filename.endswith(".npy") or info.filename[:-4] in data:
                raise ConfigError(f"{path}: unexpected or duplicate archive member {info.filename!r}")
            try:
                data[info.filename[:-4]] = _read_member(path, zf, info)
            except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
                raise corrupted(exc) from None
    return data


def _read_member(path, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    """One .npy member: header checked against the member's declared size, then exactly its bytes read."""
    fmt = np.lib.format
    with zf.open(info) as fh:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh, max_header_size=MAX_NPY_HEADER)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh, max_header_size=MAX_NPY_HEADER)
        else:
            raise ConfigError(f"{path}: array {info.filename!r} has .npy format version {version}, not 1.0 or 2.0")
        if dtype.hasobject or dtype.kind not in "biufcSU":
            raise ConfigError(f"{path}: array {info.filename!r} has dtype {dtype}; a Result holds numbers only")
        nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if nbytes > info.file_size:
            raise ConfigError(f"{path}: array {info.filename!r} declares shape {shape} ({nbytes} bytes) but its "
                              f"archive member holds {info.file_size} bytes")
        buf = bytearray(nbytes)
        if fh.readinto(buf) != nbytes or fh.read(1):
            raise ConfigError(f"{path}: array {info.filename!r} is truncated or has trailing bytes (corrupted)")
    return np.frombuffer(buf, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def _header(path, raw) -> dict:
    if raw is None:
        raise ConfigError(f"{path}: not a flexarm Result file (no header)")
    try:
        header = json.loads(np.asarray(raw, dtype=np.uint8).tobytes().decode("utf-8"))
    except (ValueError, TypeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: malformed Result header ({exc})") from None
    if not isinstance(header, dict):
        raise ConfigError(f"{path}: malformed Result header (a JSON {type(header).__name__}, not an object)")
    if header.get("format") != "flexarm.Result" or header.get("version") != FORMAT_VERSION:
        raise ConfigError(f"{path}: format {header.get('format')!r} version {header.get('version')!r} "
                          f"is not flexarm.Result version {FORMAT_VERSION}")
    for key, kind in (("sha256", str), ("meta", dict)):
        if not isinstance(header.get(key), kind):
            raise ConfigError(f"{path}: malformed Result header: {key!r} missing or not a {kind.__name__} "
                              f"(got {type(header.get(key)).__name__})")
    return header


def _check_layout(path, data: dict[str, np.ndarray]) -> None:
    """t (T,), x (T, 2n or 4n), u (T, n), ref.q..(T, n), y./internals. (T, ...), ee/ee_ref (T, 3)."""
    for key in ("t", "x", "u", "ref.q"):
        if key not in data:
            raise ConfigError(f"{path}: Result array {key!r} is missing")
    t, x, u = data["t"], data["x"], data["u"]
    if t.ndim != 1 or u.ndim != 2 or x.ndim != 2:
        raise ConfigError(f"{path}: t, x, u have shapes {t.shape}, {x.shape}, {u.shape}; expected (T,), "
                          "(T, 4n), (T, n)")
    T, n = t.shape[0], u.shape[1]
    if n < 1 or x.shape[1] not in (2 * n, 4 * n):
        raise ConfigError(f"{path}: x has {x.shape[1]} columns for n = {n} joints (expected 4n, or 2n rigid)")
    for key, arr in data.items():
        head = key.split(".", 1)[0]
        if head not in ("t", "x", "u", "ref", "y", "internals", "ee", "ee_ref") or (head in ("ref", "y", "internals")
                                                                                   and "." not in key):
            raise ConfigError(f"{path}: unexpected array {key!r} in a Result file")
        want = {"ref": (T, n), "ee": (T, 3), "ee_ref": (T, 3)}.get(head)
        if arr.ndim == 0 or arr.shape[0] != T or (want is not None and arr.shape != want):
            raise ConfigError(f"{path}: array {key!r} has shape {arr.shape}; expected "
                              f"{want if want is not None else (T, '...')} for T = {T} samples (ragged arrays)")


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

