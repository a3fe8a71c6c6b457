"""The sample kernel: a :class:`~flexarm.sim.loop.ClosedLoop` run sample after sample along a grid.

One kernel serves ``simulate`` (:meth:`Kernel.run`) and every rollout of ``simulate_batch``
(:meth:`Kernel.sample` per rollout, then one batched compiled step); ``sampled_stability`` runs the
same :class:`~flexarm.sim.loop.ClosedLoop` one period at a time (:meth:`ClosedLoop.period`).

* :func:`sample_grid`: the instants t_k = k T and the reference tabulated on them (:class:`SampleGrid`).
* :class:`Buffers`: the run's arrays X (states), U (torques), Y (sensor outputs) and the logged internals.
* :class:`Kernel`: per sample k, :meth:`~Kernel.sample` (measure, then observer -> law -> saturation,
  U[k] written) and :meth:`~Kernel.advance` (X[k + 1] from X[k] with U[k] held, both checked for
  divergence). Which code does each is chosen once, when the kernel is built:

  - measure and decide: with ideal sensors, no observer and no saturation (the common case) the law
    gets read-only views of the state row X[k] (a2 by :func:`flexarm.sim.sensors.computed_acceleration`)
    and nothing else runs (:meth:`ClosedLoop.law`); otherwise the sensor chain and
    :meth:`ClosedLoop.decide` (observer, law, saturation);
  - advance: the compiled RK4 step bound to X and U when the plant has one, else the Python RK4
    (:func:`flexarm.sim.loop.rk4`) or the reference integrator, through :meth:`ClosedLoop.advance`;
    both report a bad torque or a runaway state with the same codes (:func:`native_failure`).
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass
from itertools import repeat

import numpy as np

from flexarm.errors import ConfigError, NonFiniteError
from flexarm.protocols import logs_internals
from flexarm.signals import SIGNALS, ReferenceSample
from flexarm.sim._native import release
from flexarm.sim.loop import mode_times, readonly
from flexarm.sim.result import REF_KEYS, Result
from flexarm.sim.sensors import computed_acceleration
from flexarm.validation import check_sample_time, check_time


# ----------------------------------------------------------------------------- the sample grid
@dataclass(frozen=True, eq=False)
class SampleGrid:
    """The samples of one run and the reference tabulated on them (:func:`sample_grid`).

    Attributes
    ----------
    T : float
        Sample time [s].
    t : (N,) ndarray
        The instants t_k = k T [s].
    R : dict
        {key of :data:`flexarm.sim.result.REF_KEYS`: (N, n)}: q1d [rad] and its four derivatives at t.
    ee_ref : (N, 3) ndarray or None
        The desired end point [m] when the reference has one.
    modes_q : (P, n) ndarray
        q1d [rad] at the instants where the plant's fastest mode is sized (:func:`flexarm.sim.loop.mode_times`).
    """

    T: float
    t: np.ndarray
    R: dict
    ee_ref: np.ndarray | None
    modes_q: np.ndarray

    @property
    def N(self) -> int:
        """Number of samples."""
        return len(self.t)

    def rows(self):
        """The reference row by row: tuples (t_k, q1d, q̇1d, q̈1d, q1d⁽³⁾, q1d⁽⁴⁾, x_d or None), the fields of
        a :class:`~flexarm.signals.ReferenceSample`, as read-only views (the laws cannot rewrite the
        reference; the tables themselves stay writable for the Result)."""
        ee = None if self.ee_ref is None else readonly(self.ee_ref)
        return zip(self.t.tolist(), *(readonly(self.R[key]) for key in REF_KEYS),
                   repeat(None) if ee is None else ee, strict=False)  # repeat(None) is endless


def sample_grid(reference, duration: float | None, sample_time: float) -> SampleGrid:
    """The checked sample grid of a run of ``duration`` [s] (default and maximum: ``reference.duration``)
    at ``sample_time`` [s], the reference tabulated on it and at the fastest-mode instants in one go."""
    T_ref = float(reference.duration)
    duration = check_time(T_ref if duration is None else duration, "duration")
    if duration > T_ref + 1e-9:
        raise ConfigError(f"duration {duration} s is longer than the reference ({T_ref} s)")
    T = check_sample_time(sample_time)
    t = np.arange(sample_count(duration, T)) * T
    R, ee_ref, modes_q = tabulate_reference(reference, t, mode_times(reference))
    return SampleGrid(T, t, R, ee_ref, modes_q)


def sample_count(duration: float, T: float) -> int:
    """Samples N of a run of ``duration`` [s] at period T [s]: t_k = k T for k = 0..N-1, N = floor(duration/T) + 1.

    ConfigError when T exceeds the duration; when the duration is not a whole number of periods (beyond
    1e-9 relative) the run ends at the last sample before it, t_{N-1} = floor(duration/T)·T, with a warning."""
    if T > duration * (1 + 1e-12):
        raise ConfigError(f"sample_time {T} s exceeds the duration {duration} s: the run would be one sample")
    periods = duration / T
    whole = int(np.floor(periods + 1e-9))
    if periods - whole > 1e-9 * max(periods, 1.0):
        warnings.warn(f"flexarm: duration {duration} s is not a whole number of sample periods ({T} s): the run "
                      f"ends at the last sample before it, t = {whole * T:.6g} s", UserWarning, stacklevel=4)
    return whole + 1


def tabulate_reference(reference, t, extra=()) -> tuple[dict, np.ndarray | None, np.ndarray]:
    """The reference on the grid ``t`` (N,) [s] as the simulator tabulates it (also for
    :func:`flexarm.analysis.l2_gain_run`): ({key of REF_KEYS: (N, n)} of q1d [rad] and its four derivatives,
    desired end point (N, 3) [m] or None) and q1d at the ``extra`` instants (P, n); one vectorised
    ``sample`` call when the reference offers it."""
    N = len(t)
    if hasattr(reference, "sample"):
        table = reference.sample(np.concatenate([t, extra]))
        R = {key: np.ascontiguousarray(table[key][:N]) for key in REF_KEYS}
        x = table.get("x")
        return R, None if x is None else np.ascontiguousarray(x[:N]), np.asarray(table["q"][N:])
    samples = [reference(float(tk)) for tk in t]
    R = {key: np.array([r.derivative(i) for r in samples], dtype=float) for i, key in enumerate(REF_KEYS)}
    ee_ref = None if samples[0].x is None else np.array([r.x for r in samples], dtype=float)
    return R, ee_ref, np.array([reference(float(te)).q for te in extra], dtype=float)


# ----------------------------------------------------------------------------- the buffers
class Buffers:
    """The arrays one run writes, N samples of an n-joint plant.

    Attributes
    ----------
    X : (N, 4n) ndarray
        Plant states (q1, v1, q2, v2) [rad, rad/s]; X[0] = x0 (default: on the reference, q2 at the static
        spring equilibrium, v2 = v1).
    U : (N, n) ndarray
        Applied torques [N m], NaN until written (a row still NaN was not reached).
    Y : dict
        {signal of :data:`flexarm.signals.SIGNALS`: (N, n)}: what the sensors delivered.
    internals : Recorder
        What the law and the observer logged.
    """

    def __init__(self, plant, grid: SampleGrid, x0=None):
        n, N = plant.n, grid.N
        q0, dq0 = grid.R["q"][0], grid.R["dq"][0]
        x = plant.state(q0, dq0, None, dq0) if x0 is None else np.array(x0, dtype=float)
        if x.shape != (4 * n,) or not np.all(np.isfinite(x)):
            raise ConfigError(f"x0 must be a finite state of shape ({4 * n},), got shape {x.shape}")
        self.X, self.U = np.empty((N, 4 * n)), np.full((N, n), np.nan)
        self.X[0] = x
        self.Y = {s: np.empty((N, n)) for s in sorted(SIGNALS)}
        self.internals = Recorder(N)

    def signal_rows(self, signals) -> list[tuple[str, list]]:
        """Per state signal (q1, v1, q2, v2) in ``signals``, the list of its read-only row views into X (rows
        filled as the run goes): with ideal sensors y[sig] at sample k is X[k, slice of sig]."""
        n = self.U.shape[1]
        X = self.X.view()
        X.flags.writeable = False  # the rows handed to the laws: a law cannot move the plant
        return [(sig, list(X[:, i * n:(i + 1) * n])) for i, sig in enumerate(("q1", "v1", "q2", "v2"))
                if sig in signals]

    def samples_done(self) -> int:
        """The samples whose torque was written (U is NaN-filled before the run)."""
        bad = np.flatnonzero(np.isnan(self.U).any(axis=1))
        return int(bad[0]) if len(bad) else len(self.U)


class Recorder:
    """What the law (and observer) log, one preallocated (N, ...) buffer per name, row k written at
    sample k (a copy: laws may reuse their arrays); rows of samples where a name was not logged are NaN."""

    def __init__(self, N: int):
        self.N, self.buffers = N, {}

    def buffer(self, name: str, shape: tuple) -> np.ndarray:
        """The ``(N, *shape)`` buffer of ``name`` (made NaN-filled on first use), for a compiled law that writes
        its rows itself."""
        buf = self.buffers.get(name)
        if buf is None:
            buf = self.buffers[name] = np.full((self.N, *shape), np.nan)
        return buf

    def record(self, k: int, items) -> None:
        buffers = self.buffers
        for name, val in items:
            buf = buffers.get(name)
            if buf is None:
                buf = buffers[name] = np.full((self.N, *np.shape(val)), np.nan)
            buf[k] = val

    def arrays(self, k_done: int) -> dict[str, np.ndarray]:
        return {name: buf[:k_done] for name, buf in self.buffers.items()}


# ----------------------------------------------------------------------------- the kernel
def compiled_law(loop):
    """The law of ``loop`` as a compiled kernel the compiled plant runs with it (one C call per stretch of
    samples), or None: it needs the fast path (:func:`fast_path`), the compiled plant step, a law that offers
    a kernel (:meth:`flexarm.protocols.Law.compiled`) and logs nothing or what the kernel logs (its ``logs``),
    and, for a kernel with rigid-body terms, the law's model being the plant's own (the kernel evaluates the
    plant's Pinocchio model)."""
    if loop.native is None or not fast_path(loop):
        return None
    offer = getattr(loop.controller, "compiled", None)
    law = offer() if callable(offer) else None
    if law is None or (logs_internals(loop.controller) and not law.logs):
        return None
    if law.model is not None and getattr(getattr(law.model, "arm", None), "model", None) is not loop.plant.arm.model:
        return None
    return law


#: samples per compiled call of a whole-rollout run (between them: the progress bar and Ctrl-C)
CHUNK = 1000


def fast_path(loop) -> bool:
    """Whether sample k of ``loop`` is the law alone on the state row: ideal sensors (the chain would
    hand over the plant's own values), no observer, no saturation."""
    return loop.chain.ideal and loop.observer is None and loop.limit is None


class Kernel:
    """One run of ``loop`` (a :class:`~flexarm.sim.loop.ClosedLoop`) along ``grid`` into fresh
    :class:`Buffers` from ``x0`` (4n,) (default: on the reference).

    Parameters
    ----------
    loop : ClosedLoop
        Plant, law, sensors, observer, saturation and integrator of the run.
    grid : SampleGrid
        Its samples (``grid.T`` is ``loop.T``).
    x0 : (4n,), optional
        Initial plant state.
    runaway : float
        A state entry above this magnitude counts as divergence (as does any non-finite value).
    progress : bool
        Show a progress bar (tqdm) during :meth:`run`.
    """

    def __init__(self, loop, grid: SampleGrid, x0=None, *, runaway: float = 1e6, progress: bool = False):
        check_delay(loop.sensors, grid.N, grid.T)
        self.loop, self.grid, self.runaway = loop, grid, runaway
        self.buffers = b = Buffers(loop.plant, grid, x0)
        self.X, self.U, self.Y, self.internals = b.X, b.U, b.Y, b.internals
        self.bar = _progress(grid.N) if progress else None
        n = loop.n
        self._ideal = loop.chain.ideal
        self._need_a2 = "a2" in loop.needed
        self._v2 = slice(3 * n, 4 * n)
        self._logs = logs_internals(loop.controller) or loop.observer is not None
        self._internals = getattr(loop.controller, "internals", None) if self._logs else None
        self._law = loop.law
        #: sample(k, r): U[k] from the measurement of X[k] and the reference sample r
        self.sample = self._sample_direct if fast_path(loop) else self._sample_general
        #: advance(k) -> -1, or the code of a bad U[k] or a runaway X[k + 1] (see native_failure)
        if loop.native is not None:  # checks U[k], steps into X[k + 1] (if any) and checks it, in C++
            self.advance = loop.native.bind(self.X, self.U, loop.T / loop.substeps, loop.substeps, runaway)
        else:
            self.advance = self._advance_python
        #: the law as a compiled kernel (None: the Python law every sample); bound with the reference
        self.compiled = compiled_law(loop)
        if self.compiled is not None:  # (the signals it logs: rows of the run's internals, written in C)
            logs = {name: self.internals.buffer(name, (n,)) for name in self.compiled.logs}
            loop.native.set_law(self.compiled, grid.R, logs)

    @functools.cached_property
    def _cols(self) -> list:
        """The read-only row views of X that ideal sensors hand over (made on first use: a run with a
        compiled law never needs them)."""
        return self.buffers.signal_rows(self.loop.needed)

    # --- per sample
    def measure(self, k: int) -> dict:
        """What the sensors deliver at sample k, read-only (n,) arrays: with ideal sensors views of the state
        row X[k] (the declared signals; a2 by :meth:`ideal_a2`), else the sensor chain's output (every
        signal, also written into Y[:, k])."""
        if self._ideal:
            y = {sig: col[k] for sig, col in self._cols}
            if self._need_a2:
                y["a2"] = self.ideal_a2(k)
            return y
        y = self.loop.measure(self.X[k])
        for sig, rows in self.Y.items():
            rows[k] = y[sig]
        return y

    def ideal_a2(self, k: int) -> np.ndarray:
        """What ideal sensors deliver as a2 at sample k: :func:`flexarm.sim.sensors.computed_acceleration` of
        the plant's motor velocity, (v2(t_k) - v2(t_{k-1})) / T [rad/s²] (zeros at k = 0), read-only (n,)."""
        X, v2 = self.X, self._v2
        a2 = computed_acceleration(X[k, v2], X[k - 1, v2] if k else None, self.grid.T)
        a2.flags.writeable = False
        return a2

    def _sample_direct(self, k: int, r: ReferenceSample) -> None:
        """Ideal sensors, no observer, no saturation: the law on the state row."""
        self.U[k] = self._law(r[0], self.measure(k), r, first=k == 0)
        if self._logs:
            self._log(k, None)

    def _sample_general(self, k: int, r: ReferenceSample) -> None:
        """Sensor chain (or the state row), observer, law, saturation."""
        u, est = self.loop.decide(k, self.measure(k), r, first=k == 0)
        if self._logs:
            self._log(k, est)
        self.U[k] = u

    def _log(self, k: int, est) -> None:
        items = self._internals() if self._internals is not None else None
        if items:
            self.internals.record(k, items.items())
        if est is not None:
            self.internals.record(k, (("observer.q1_hat", est.q1), ("observer.v1_hat", est.v1)))

    def _advance_python(self, k: int) -> int:
        """The Python twin of the compiled ``advance(k)``: checks U[k], writes X[k + 1] (unless k is the last
        sample) and checks it; same codes."""
        X, U, n = self.X, self.U, self.loop.n
        bad = _divergence(U[k], 1e300)
        if bad is not None:
            return 4 * n + bad
        if k == len(U) - 1:
            return -1
        x_next = self.loop.advance(k, X[k], U[k])
        bad = _divergence(x_next, self.runaway)
        if bad is not None:
            return bad
        X[k + 1] = x_next
        return -1

    def failure(self, code: int, k: int) -> tuple:
        """(time, signal, joint, reason) of an ``advance(k)`` report."""
        return native_failure(code, k, self.grid.T, self.loop.n, self.loop.ctl_name)

    # --- a whole run
    def run_compiled(self, k0: int, k1: int) -> tuple[int, int]:
        """Samples k0 <= k < k1 with the compiled law in the compiled loop (``NativePlant.run`` of the compiled plant):
        (-1, k1), or (code, k) of the first failing sample."""
        return self.loop.native.run(k0, k1)

    def run(self) -> tuple[int, str, tuple | None]:
        """All samples, or up to the first divergence; returns (samples done, status, failure). Ctrl-C keeps
        the samples that finished (status "interrupted"); an exception of the law, observer or sensor chain
        propagates (:meth:`stopped_by` says what was done). With a compiled law the samples run in C, in
        stretches of :data:`CHUNK` (the bar and Ctrl-C act between them)."""
        if self.compiled is not None:
            return self._run_compiled()
        sample, advance, bar = self.sample, self.advance, self.bar
        new_sample = tuple.__new__
        try:
            for k, row in enumerate(self.grid.rows()):
                sample(k, new_sample(ReferenceSample, row))  # = ReferenceSample(*row), without keyword parsing
                code = advance(k)
                if code != -1:
                    return k + 1, "diverged", self.failure(code, k)
                if bar is not None:
                    bar.update(1)
        except KeyboardInterrupt:  # Ctrl-C: keep what finished
            return self.buffers.samples_done(), "interrupted", None
        finally:
            if bar is not None:
                bar.close()
        return self.grid.N, "ok", None

    def _run_compiled(self) -> tuple[int, str, tuple | None]:
        N, bar = self.grid.N, self.bar
        k0 = 0
        try:
            while k0 < N:
                k1 = min(k0 + CHUNK, N)
                code, k = self.run_compiled(k0, k1)
                if code != -1:
                    return k + 1, "diverged", self.failure(code, k)
                if bar is not None:
                    bar.update(k1 - k0)
                k0 = k1
        except KeyboardInterrupt:  # Ctrl-C between two stretches: keep what finished
            return self.buffers.samples_done(), "interrupted", None
        finally:
            if bar is not None:
                bar.close()
        return N, "ok", None

    def stopped_by(self, exc: Exception) -> tuple[int, str, tuple | None]:
        """(samples done, status, failure) after the law, observer or sensor chain raised ``exc``.

        The samples done are the rows of U written before. A :class:`~flexarm.errors.NonFiniteError` (the
        law computed with NaN or inf, e.g. from a diverged internal state) is a divergence: (k + 1,
        "diverged", a bad-torque failure at t_k), as when a law returns a non-finite torque. Anything
        else: (k, "error", None)."""
        k, N, loop = self.buffers.samples_done(), self.grid.N, self.loop
        if isinstance(exc, NonFiniteError) and k < N:
            index = exc.index if exc.index is not None and 0 <= exc.index < loop.n else 0
            return k + 1, "diverged", (k * self.grid.T, "u", index,
                                       f"{loop.ctl_name} could not compute a finite torque ({exc})")
        return k, "error", None

    def result(self, k_done: int, status: str, failure: tuple | None, wall: float, *,
               ee: np.ndarray | None = None, ee_ref: np.ndarray | None = None) -> tuple[Result, str | None]:
        """The Result of the first ``k_done`` samples (divergence described in meta) and the divergence
        message (None without a failure); ``wall`` the perf_counter at the start. Hands the compiled twin
        back. ``ee`` (k_done, 3) and ``ee_ref`` (>= k_done, 3) [m], when given, are the end-effector positions
        along X and the reference that a batch computed for all its rollouts at once (the same calls)."""
        loop, grid = self.loop, self.grid
        plant, n = loop.plant, loop.n
        X, U, Y = self.X[:k_done], self.U[:k_done], self.Y
        if loop.chain.ideal and k_done:  # what ideal sensors delivered along X (as SensorChain.measure)
            for i, sig in enumerate(("q1", "v1", "q2", "v2")):
                Y[sig][:k_done] = X[:, i * n:(i + 1) * n]
            Y["a2"][0] = 0.0
            Y["a2"][1:k_done] = computed_acceleration(X[1:, 3 * n:], X[:-1, 3 * n:], grid.T)
        wall = time.perf_counter() - wall
        R = {key: v[:k_done] for key, v in grid.R.items()}
        arm, native = plant.arm, loop.native
        if ee_ref is None and grid.ee_ref is not None:
            ee_ref = grid.ee_ref
        ee_ref = None if ee_ref is None else ee_ref[:k_done]
        if ee is None:
            ee = _ee_along(arm, native, X[:, :n])
        if ee_ref is None and k_done:
            ee_ref = _ee_along(arm, native, R["q"])
        meta = {
            "plant": plant.name, "robot": arm.name, "controller": type(loop.controller).__name__,
            "measures": sorted(loop.measures), "sample_time": loop.T, "substeps": loop.substeps,
            "fastest_mode": loop.fastest, "method": loop.method, "status": status, "wall_time": wall,
            "simulated_time": float(grid.t[k_done - 1]) if k_done else 0.0, "joint_names": list(arm.joint_names),
            "ee_frame": arm.ee_frame,
        }
        result = Result(t=grid.t[:k_done], x=X, u=U, ref=R, y={s: v[:k_done] for s, v in Y.items()},
                        internals=self.internals.arrays(k_done), ee=ee, ee_ref=ee_ref, meta=meta)
        release(native)  # the compiled twin goes back to the pool for the next run on this plant
        if failure is None:
            return result, None
        t_fail, part, joint, why = failure
        jname = arm.joint_names[joint]
        result.meta["divergence"] = {"time": float(t_fail), "joint": jname, "signal": part, "reason": why}
        msg = (f"simulation diverged at t = {t_fail:.4f} s: {why} ({part} of joint {jname!r}); "
               f"the last finite state at t = {result.t[-1]:.4f} s is kept in the partial result "
               f"({len(result.t)} samples)")
        return result, msg


def _ee_along(arm, native, Q: np.ndarray) -> np.ndarray:
    """End-effector positions (rows, 3) [m] at the configurations Q (rows, n): the compiled twin's C loop when
    there is one (the same Pinocchio calls), else ``arm.frame_position`` row by row."""
    if native is not None:
        return native.frame_positions(Q, arm.ee_frame_id)
    return np.array([arm.frame_position(q) for q in Q]) if len(Q) else np.zeros((0, 3))


def check_delay(sensors, N: int, T: float) -> None:
    """ConfigError when the sensor delay (whole samples) is at least the run's length: the law would never
    see a measurement after t = 0."""
    delay = int(sensors.delay)
    if N > 1 and delay >= N - 1:
        raise ConfigError(f"the sensor delay of {delay} samples ({delay * T:g} s) is not shorter than the run "
                          f"({N - 1} sample periods, {(N - 1) * T:g} s): the law would never see a measurement "
                          "after t = 0")


def native_failure(code: int, k: int, T: float, n: int, name: str) -> tuple:
    """(time, signal, joint, reason) of an ``advance(k)`` report at sample k: code >= 4n is a bad torque
    U[k][code - 4n], code in [0, 4n) the first bad entry of X[k + 1] (see ``fj_advance``)."""
    if code >= 4 * n:
        return k * T, "u", code - 4 * n, _BAD_TORQUE.format(name)
    return (k + 1) * T, *_which(code, n), _RUNAWAY


_RUNAWAY = "the plant state became non-finite or ran away"
_BAD_TORQUE = "{} returned a non-finite torque"


def _divergence(z: np.ndarray, bound: float) -> int | None:
    """Index of the first non-finite or runaway entry of z, or None (fast path: one max; NaN fails it)."""
    if np.abs(z).max() < bound:
        return None
    ok = np.isfinite(z) & (np.abs(z) < bound)
    if ok.all():
        return None
    return int(np.flatnonzero(~ok)[0])


def _which(idx: int, n: int) -> tuple[str, int]:
    """Index into x = (q1, v1, q2, v2) -> (signal name, joint index)."""
    return ("q1", "v1", "q2", "v2")[idx // n], idx % n


def _progress(total: int):
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, unit="sample", desc="simulate", leave=False, mininterval=0.5)
