"""The identification data set: what an experiment logged, simulated or real, in one type.

Signals (all at link level, the convention of (2.2.5)-(2.2.6); rows are samples t_k = t_0 + k T):

==========  =========  ==========  ================================================================
field       shape      unit        meaning
==========  =========  ==========  ================================================================
``t``       (N,)       s           sample times, uniformly spaced by ``sample_time``
``q2``      (N, n)     rad         motor positions at link level, q2 = q_m / G_r (motor encoders)
``u``       (N, n)     N m         motor torque at link level (from the motor current), held on
                                   [t_k, t_k+1)
``q1``      (N, n)     rad         link positions (link encoders), optional
``v1, v2``  (N, n)     rad/s       link / motor velocities, optional (estimators differentiate the
                                   positions unless told to use these)
``tau``     (N, n)     N m         joint (spring) torque Ks (q2 - q1) from joint-torque sensors, optional
``a1, a2``  (N, n)     rad/s²      link / motor accelerations, optional; set by
                                   :func:`flexarm.identify.run_experiment` on noiseless runs from the
                                   plant's own dynamics (exact), used by ``derivatives="exact"``
==========  =========  ==========  ================================================================

Files (:func:`load`, :meth:`IdentificationData.save`): a CSV (or Parquet, when pandas has a Parquet engine)
with one row per sample and the columns ``t``, then ``<signal>_<joint>`` for every signal present and
every joint, e.g. ``t, q2_joint1, q2_joint2, u_joint1, u_joint2, q1_joint1, q1_joint2``. ``q2_*`` and
``u_*`` are required for every joint, the other signals are all-or-nothing per signal. Lines starting
with ``#`` are comments. A real arm's log converted to these columns goes through the same estimators.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from flexarm.errors import ConfigError

#: The per-joint signals of a data set, in file column order.
SIGNALS = ("q2", "u", "q1", "v1", "v2", "tau", "a1", "a2")
#: Signals every data set must have.
REQUIRED = ("q2", "u")
#: Relative spread of the time steps accepted as uniform sampling.
UNIFORM_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class IdentificationData:
    """One identification experiment (see the module docstring for the signals and their units).

    Parameters
    ----------
    t : (N,)
        Sample times [s], uniformly spaced (N >= 3).
    q2, u : (N, n)
        Motor positions [rad] and motor torques [N m] at link level.
    joint_names : sequence of str
        The n joint names (as the arm's ``joint_names``).
    q1, v1, v2, tau, a1, a2 : (N, n), optional
        Link positions, velocities, joint torques and accelerations.
    sample_time : float, optional
        T [s]; default: the spacing of ``t`` (checked to be uniform within :data:`UNIFORM_TOL`).
    meta : dict
        Free-form information (source, sensors, truth of a simulated experiment, ...).
    """

    t: np.ndarray
    q2: np.ndarray
    u: np.ndarray
    joint_names: tuple[str, ...]
    q1: np.ndarray | None = None
    v1: np.ndarray | None = None
    v2: np.ndarray | None = None
    tau: np.ndarray | None = None
    a1: np.ndarray | None = None
    a2: np.ndarray | None = None
    sample_time: float | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        set_ = object.__setattr__
        names = tuple(str(j) for j in self.joint_names)
        if not names or len(set(names)) != len(names):
            raise ConfigError(f"joint_names must be distinct and non-empty, got {self.joint_names!r}")
        set_(self, "joint_names", names)
        t = _array(self.t, "t")
        if t.ndim != 1 or t.size < 3:
            raise ConfigError(f"t must be a 1-D array of at least 3 sample times, got shape {t.shape}")
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.flatnonzero(dt <= 0)[0])
            raise ConfigError(f"t must increase: t[{k + 1}] = {t[k + 1]} after t[{k}] = {t[k]}")
        step = float(np.median(dt))
        if np.max(np.abs(dt - step)) > UNIFORM_TOL * step + 1e-12:
            k = int(np.argmax(np.abs(dt - step)))
            raise ConfigError(f"t must be uniformly sampled: step {dt[k]} s at t = {t[k]} s, median step {step} s "
                              "(resample the log first)")
        if self.sample_time is None:
            set_(self, "sample_time", step)
        else:
            T = float(self.sample_time)
            if not (np.isfinite(T) and T > 0) or abs(T - step) > 1e-6 * step:
                raise ConfigError(f"sample_time {self.sample_time} s does not match the spacing of t ({step} s)")
            set_(self, "sample_time", T)
        set_(self, "t", t)
        shape = (t.size, len(names))
        for sig in SIGNALS:
            value = getattr(self, sig)
            if value is None:
                if sig in REQUIRED:
                    raise ConfigError(f"signal {sig} is required")
                continue
            arr = _array(value, sig)
            if arr.ndim == 1 and shape[1] == 1:
                arr = arr[:, None]
            if arr.shape != shape:
                raise ConfigError(f"signal {sig} has shape {arr.shape}, expected {shape} (samples, joints)")
            bad = ~np.isfinite(arr)
            if bad.any():
                k, j = np.argwhere(bad)[0]
                raise ConfigError(f"signal {sig} of joint {names[j]!r} is {arr[k, j]} at t = {t[k]} s")
            set_(self, sig, arr)
        set_(self, "meta", dict(self.meta))

    # ----------------------------------------------------------------- views
    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def N(self) -> int:
        """Number of samples."""
        return self.t.size

    @property
    def duration(self) -> float:
        """t[-1] - t[0] [s]."""
        return float(self.t[-1] - self.t[0])

    def has(self, signal: str) -> bool:
        """Whether the data set carries ``signal``."""
        return getattr(self, signal) is not None

    def require(self, *signals: str, who: str) -> None:
        """ConfigError naming the first of ``signals`` that the data set lacks (``who`` needs it)."""
        for sig in signals:
            if not self.has(sig):
                raise ConfigError(f"{who} needs the signal {sig} ({_MEANING[sig]}), which this data set lacks")

    def window(self, t_from: float, t_to: float) -> IdentificationData:
        """The samples with t_from <= t <= t_to, as a new data set."""
        m = (self.t >= t_from - 1e-12) & (self.t <= t_to + 1e-12)
        if m.sum() < 3:
            raise ConfigError(f"window [{t_from}, {t_to}] s holds {int(m.sum())} samples; at least 3 are needed")
        return replace(self, t=self.t[m], **{s: getattr(self, s)[m] for s in SIGNALS if self.has(s)},
                       sample_time=self.sample_time)

    def check_joints(self, joint_names) -> None:
        """ConfigError unless the data's joints are ``joint_names`` (the arm's), in that order."""
        if tuple(joint_names) != self.joint_names:
            raise ConfigError(f"the data set's joints {list(self.joint_names)} are not the arm's {list(joint_names)}")

    # ----------------------------------------------------------------- files
    def columns(self) -> dict[str, np.ndarray]:
        """The file columns: ``t`` and ``<signal>_<joint>`` for every signal present."""
        cols = {"t": self.t}
        for sig in SIGNALS:
            if self.has(sig):
                value = getattr(self, sig)
                cols.update({f"{sig}_{j}": value[:, i] for i, j in enumerate(self.joint_names)})
        return cols

    def save(self, path) -> Path:
        """Write the data set as CSV (``.csv``, full float precision) or Parquet (``.parquet``), atomically
        (a temporary file in the same folder, then renamed over ``path``: ``flexarm._io.atomic_write``);
        returns the path."""
        import pandas as pd

        from flexarm._io import atomic_write

        path = Path(path)
        frame = pd.DataFrame(self.columns())
        if path.suffix == ".parquet":
            try:
                import io

                buf = io.BytesIO()
                frame.to_parquet(buf, index=False)
            except ImportError as exc:
                raise ConfigError(f"writing {path.name}: Parquet needs pyarrow or fastparquet ({exc})") from None
            return atomic_write(path, buf.getvalue())
        if path.suffix != ".csv":
            raise ConfigError(f"data file {str(path)!r}: the suffix must be .csv or .parquet")
        return atomic_write(path, frame.to_csv(index=False, float_format="%.17g"))


_MEANING = {"q1": "link positions, link encoders", "v1": "link velocities", "v2": "motor velocities",
            "tau": "joint torques, joint-torque sensors", "a1": "link accelerations", "a2": "motor accelerations",
            "q2": "motor positions", "u": "motor torques"}


def _array(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"signal {name} must be numbers, got {type(value).__name__}") from None
    return arr


def load(path, joint_names=None) -> IdentificationData:
    """Read a data set from a CSV or Parquet file (columns in the module docstring).

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet`` file.
    joint_names : sequence of str, optional
        The arm's joints (e.g. ``arm.joint_names``): every one must have ``q2_<joint>`` and ``u_<joint>``
        columns. Default: the joints named by the ``q2_*`` columns, in file order.

    Returns
    -------
    IdentificationData

    Raises
    ------
    ConfigError
        Missing file, unknown suffix, a missing column (named), a partially present signal, non-numeric or
        non-finite values, non-uniform sampling.
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"data file {str(path)!r} does not exist")
    try:
        if path.suffix == ".csv":
            frame = pd.read_csv(path, comment="#", skipinitialspace=True)
        elif path.suffix == ".parquet":
            frame = pd.read_parquet(path)
        else:
            raise ConfigError(f"data file {str(path)!r}: the suffix must be .csv or .parquet")
    except ImportError as exc:
        raise ConfigError(f"reading {path.name}: Parquet needs pyarrow or fastparquet ({exc})") from None
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ConfigError(f"data file {path.name} cannot be read: {' '.join(str(exc).split())}") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    return from_columns(frame, joint_names, source=str(path))


def from_columns(columns, joint_names=None, *, source: str = "columns") -> IdentificationData:
    """A data set from a mapping (or DataFrame) of columns named as in the module docstring."""
    keys = list(columns.keys())
    if "t" not in keys:
        raise ConfigError(f"{source}: missing column 't' (sample times [s]); columns: {keys}")
    if joint_names is None:
        joint_names = [k[3:] for k in keys if k.startswith("q2_")]
        if not joint_names:
            raise ConfigError(f"{source}: no q2_<joint> column (motor positions [rad]); columns: {keys}")
    joint_names = tuple(joint_names)

    def column(name: str) -> np.ndarray:
        value = np.asarray(columns[name])
        try:
            return value.astype(float)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: column {name!r} holds non-numeric values") from None

    signals = {}
    for sig in SIGNALS:
        present = [f"{sig}_{j}" in keys for j in joint_names]
        if not any(present) and sig not in REQUIRED:
            continue
        missing = [f"{sig}_{j}" for j, ok in zip(joint_names, present, strict=True) if not ok]
        if missing:
            raise ConfigError(f"{source}: missing column {missing[0]!r} ({_MEANING[sig]} of joint "
                              f"{missing[0][len(sig) + 1:]!r})")
        signals[sig] = np.column_stack([column(f"{sig}_{j}") for j in joint_names])
    return IdentificationData(t=column("t"), joint_names=joint_names, meta={"source": source}, **signals)


#: Default topic-to-signal mapping of :func:`load_bag`: sensor_msgs/msg/JointState topics, field -> signal.
BAG_TOPICS = {
    "/motor_states": {"position": "q2", "velocity": "v2", "effort": "u"},
    "/joint_states": {"position": "q1", "velocity": "v1"},
}


def load_bag(path, joint_names, topics=None) -> IdentificationData:
    """Read a ROS 2 bag (rosbag2, SQLite3 or MCAP storage, through ``rosbags``) into a data set.

    Parameters
    ----------
    path : str or Path
        The bag folder (with metadata.yaml).
    joint_names : sequence of str
        The arm's joints; every JointState message must name them (any order, extra joints ignored).
    topics : {topic: {field: signal}}, optional
        Which ``sensor_msgs/msg/JointState`` topic and field (``position``, ``velocity``, ``effort``) gives which
        signal of :data:`SIGNALS` (link level: a motor-side topic must already be divided by the gear ratio);
        default :data:`BAG_TOPICS`. The time is the message header stamp. The topic carrying ``q2`` sets the
        sample times (it must be uniformly sampled); the other topics are linearly interpolated onto them.

    Raises
    ------
    ConfigError
        rosbags missing, unreadable bag, a missing topic, a message lacking a joint or a field, a mapping to an
        unknown signal, no ``q2`` or ``u``.
    """
    try:
        from rosbags.highlevel import AnyReader
    except ImportError as exc:
        raise ConfigError(f"reading a ROS 2 bag needs the rosbags package (pip install rosbags): {exc}") from None
    path = Path(path)
    topics = BAG_TOPICS if topics is None else topics
    joint_names = tuple(joint_names)
    wanted = {}
    for topic, fields in topics.items():
        for fld, sig in fields.items():
            if sig not in SIGNALS:
                raise ConfigError(f"topics[{topic!r}][{fld!r}] maps to unknown signal {sig!r}; signals: {SIGNALS}")
            if fld not in ("position", "velocity", "effort"):
                raise ConfigError(f"topics[{topic!r}]: JointState has no field {fld!r} (position, velocity, effort)")
            wanted[sig] = (topic, fld)
    for sig in REQUIRED:
        if sig not in wanted:
            raise ConfigError(f"the topic mapping gives no {sig} ({_MEANING[sig]})")
    if not path.exists():
        raise ConfigError(f"bag {str(path)!r} does not exist")
    series = {topic: ([], {f: [] for f in fields}) for topic, fields in topics.items()}
    try:
        with AnyReader([path]) as reader:
            present = {c.topic for c in reader.connections}
            for topic in topics:
                if topic not in present:
                    raise ConfigError(f"bag {path.name}: missing topic {topic!r}; topics: {sorted(present)}")
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                stamps, fields = series[conn.topic]
                names = list(msg.name)
                missing = [j for j in joint_names if j not in names]
                if missing:
                    raise ConfigError(f"bag {path.name}: a {conn.topic} message lacks joint {missing[0]!r}")
                idx = [names.index(j) for j in joint_names]
                stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                for fld in fields:
                    values = np.asarray(getattr(msg, fld), dtype=float)
                    if values.size != len(names):
                        raise ConfigError(f"bag {path.name}: {conn.topic} field {fld!r} has {values.size} values for "
                                          f"{len(names)} joints")
                    fields[fld].append(values[idx])
    except ConfigError:
        raise
    except Exception as exc:  # rosbags raises its own error types for a corrupt or foreign bag
        raise ConfigError(f"bag {path.name} cannot be read: {type(exc).__name__}: {exc}") from None
    q2_topic = wanted["q2"][0]
    t = np.asarray(series[q2_topic][0])
    signals = {}
    for sig, (topic, fld) in wanted.items():
        ts, fields = series[topic]
        ts, values = np.asarray(ts), np.asarray(fields[fld])
        if values.shape[0] < 3:
            raise ConfigError(f"bag {path.name}: topic {topic!r} holds {values.shape[0]} messages")
        signals[sig] = values if topic == q2_topic else \
            np.column_stack([np.interp(t, ts, values[:, j]) for j in range(len(joint_names))])
    return IdentificationData(t=t, joint_names=joint_names, meta={"source": str(path), "topics": topics}, **signals)
