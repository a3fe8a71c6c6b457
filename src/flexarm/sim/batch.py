"""``simulate_batch``: many independent rollouts of one reference.

A Monte Carlo study or a gain sweep runs the same reference on many plants (or with many gain sets).
Two ways, chosen once per batch:

* every law a compiled kernel (:meth:`flexarm.protocols.Law.compiled`: motor PD, PD + gravity, rigid
  computed torque, the chapter-6 laws): whole rollouts run in parallel, one C call (``fj_run_batch``)
  per stretch of :data:`flexarm.sim.kernel.CHUNK` samples, the rollouts handed to ``threads`` OpenMP threads
  one at a time (a thread on a loaded core simply takes fewer): no barrier per sample;
* otherwise in lockstep: the B rollouts share one ReferenceSample per sample, and after the B kernels
  have each taken their sample (:meth:`flexarm.sim.kernel.Kernel.sample`: measurement, Python law) one C
  call (``fj_advance_batch``) steps all B compiled plants over the threads. Laws whose class offers the
  ``batched`` hook (:mod:`flexarm.protocols`; :class:`~flexarm.control.MotorPD` does) are called once per
  sample for all B rollouts, on their stacked measurements, instead of B times.

Each rollout's arithmetic is exactly that of ``simulate`` (tested bit for bit).
"""

from __future__ import annotations

import ctypes
import time

import numpy as np

from flexarm.errors import ConfigError
from flexarm.protocols import batched_law
from flexarm.signals import Measurement, ReferenceSample
from flexarm.sim._native import frame_positions_batch, library, release
from flexarm.sim.kernel import CHUNK, Kernel, sample_grid
from flexarm.sim.loop import ClosedLoop, as_torque, fastest_modes
from flexarm.sim.runner import simulate
from flexarm.sim.sensors import Sensors, computed_acceleration


def simulate_batch(plants, controllers, reference, *, duration: float | None = None, sample_time: float = 0.002,
                   x0=None, runaway: float = 1e6, threads: int = 1, group: int = 32) -> list:
    """Run rollout b = (``plants[b]``, ``controllers[b]``) against ``reference`` for b = 0..B-1, in lockstep.

    Each rollout gives the same Result as ``simulate(plants[b], controllers[b], reference,
    duration=duration, sample_time=sample_time, x0=x0[b], runaway=runaway, on_divergence="return")``
    with ideal sensors and no observer, bit for bit. A rollout that diverges stops there (partial
    Result, ``meta["status"] == "diverged"``, ``meta["divergence"]`` as ``simulate`` writes it) and the
    others go on. ``meta["wall_time"]`` of every Result is the wall time of the whole batch; a rollout of the
    lockstep loop (Python laws) also says in ``meta["lockstep_threads"]`` how many of its group's samples ran
    their plant steps on how many threads ({threads: samples}, :class:`ThreadChoice`).

    Parameters
    ----------
    plants : FlexibleJointArm or sequence of B of them
        One plant for every rollout, or one per rollout (plain models: no payload, no disturbances,
        no continuous joints, which the compiled step covers).
    controllers : sequence of B laws
        Distinct objects (a law keeps state between samples), each declaring ``measures``. Laws of one class
        with the ``batched`` hook (:func:`flexarm.protocols.batched_law`) are called once per sample for all.
    reference : Reference
        Shared by all rollouts; its tabulated arrays are handed to the laws read-only.
    duration, sample_time, runaway
        As for :func:`flexarm.sim.simulate` [s, s, -].
    x0 : (B, 4n), optional
        Initial plant states (default: each plant on the reference at its static equilibrium).
    threads : int
        OpenMP threads (1: none). With compiled laws whole rollouts run on them; with Python laws only the
        plant steps do (the laws run in Python on one core, so a second thread pays off only when the
        plant step dominates; benchmarks/bench_batch.py measures both), and the loop keeps ``threads`` or one
        thread, whichever its blocks of samples measure faster (:class:`ThreadChoice`: a core held by
        another process does not make the batch slower than one thread).
    group : int
        Rollouts run in lockstep at a time (the groups one after the other, sharing the tabulated
        reference): every sample of a group touches all its models and buffers, and past a few dozen
        7-DOF models they no longer fit the cache (panda, 2 cores: 32 in lockstep beat 64).

    Returns
    -------
    list of Result
        One per rollout, in the order of ``controllers``.

    Notes
    -----
    Without the compiled step (``FLEXARM_NATIVE=0``, no compiler) the rollouts run one after the other
    through ``simulate``: same Results.
    """
    controllers = list(controllers)
    B = len(controllers)
    if B == 0:
        raise ConfigError("controllers is empty: give one law per rollout")
    plants = [plants] * B if not isinstance(plants, (list, tuple)) else list(plants)
    if len(plants) != B:
        raise ConfigError(f"{len(plants)} plants for {B} controllers: give one plant, or one per rollout")
    if len({id(c) for c in controllers}) != B:
        raise ConfigError("controllers must be distinct objects (a law keeps state between samples)")
    if int(threads) != threads or threads < 1:
        raise ConfigError(f"threads must be a positive integer, got {threads!r}")
    if int(group) != group or group < 1:
        raise ConfigError(f"group must be a positive integer, got {group!r}")
    x0s = [None] * B if x0 is None else list(np.asarray(x0, dtype=float))
    if len(x0s) != B:
        raise ConfigError(f"x0 has {len(x0s)} rows for {B} rollouts")
    grid = sample_grid(reference, duration, sample_time)  # one for all; its rows reach the laws read-only
    # every plant's step sized at once (the same values as one by one); a plant of the wrong size is left to
    # ClosedLoop, which names the mismatch
    sized = all(getattr(reference, "n", p.n) == p.n for p in plants)
    fastest = fastest_modes(plants, grid.modes_q, grid.T) if sized else [None] * B
    loops = [ClosedLoop(p, c, reference, sample_time=grid.T, sensors=Sensors(), mode_configurations=grid.modes_q,
                        fastest=f)
             for p, c, f in zip(plants, controllers, fastest, strict=True)]
    lib = library() if all(loop.native is not None for loop in loops) else None
    if lib is None:
        for loop in loops:
            release(loop.native)
        return [simulate(p, c, reference, duration=duration, sample_time=grid.T, x0=x, runaway=runaway,
                         on_divergence="return")
                for p, c, x in zip(plants, controllers, x0s, strict=True)]
    kernels = [Kernel(loop, grid, x, runaway=runaway) for loop, x in zip(loops, x0s, strict=True)]
    wall = time.perf_counter()
    done, status, failure, split = [], [], [], [None] * B
    if all(kernel.compiled is not None for kernel in kernels):
        done, status, failure = _parallel(lib, kernels, int(threads))
    else:
        batched = batched_law(controllers) if all(kernel.sample == kernel._sample_direct for kernel in kernels) \
            else None
        for i in range(0, B, int(group)):
            *part, samples = _lockstep(lib, kernels[i:i + group], grid.rows(), int(threads), batched)
            for acc, got in zip((done, status, failure), part, strict=True):
                acc.extend(got)
            split[i:i + group] = [samples] * len(part[0])
    ee, ee_ref = _end_effector(lib, kernels, done, int(threads))
    results = []
    for b, kernel in enumerate(kernels):
        result, message = kernel.result(done[b], status[b], failure[b], wall, ee=ee[b], ee_ref=ee_ref[b])
        if message is not None:
            result.meta["divergence"]["message"] = message
        if split[b] is not None:
            result.meta["lockstep_threads"] = dict(split[b])
        results.append(result)
    wall = time.perf_counter() - wall
    for result in results:
        result.meta["wall_time"] = wall
    return results


def _end_effector(lib, kernels, done, threads: int) -> tuple[list, list]:
    """Per rollout the end-effector positions along its first ``done[b]`` states and along the reference
    (None where the reference tabulates them): one C call over the threads for the rollouts, one for the
    reference, once per distinct arm (rollouts of one plant share it; each keeps the rows it needs). Two calls,
    as a compiled twin must not serve two threads at once. The calls of
    :meth:`~flexarm.sim.kernel.Kernel.result`, so the same bits."""
    grid = kernels[0].grid
    natives = [kernel.loop.native for kernel in kernels]
    n_of = [kernel.loop.n for kernel in kernels]
    Qs = [kernel.X[:k, :n] for kernel, k, n in zip(kernels, done, n_of, strict=True)]
    fids = [kernel.loop.plant.arm.ee_frame_id for kernel in kernels]
    owner = {}  # id(arm) -> index of the first rollout on it (its compiled twin computes the arm's ee_ref)
    if grid.ee_ref is None:
        for b, kernel in enumerate(kernels):
            owner.setdefault(id(kernel.loop.plant.arm), b)
    firsts = list(owner.values())
    rows = max(done) if done else 0
    ee = frame_positions_batch(lib, natives, Qs, fids, threads)
    refs = frame_positions_batch(lib, [natives[b] for b in firsts], [grid.R["q"][:rows]] * len(firsts),
                                 [fids[b] for b in firsts], threads)
    shared = dict(zip(owner, refs, strict=True))
    ee_ref = [shared.get(id(kernel.loop.plant.arm)) for kernel in kernels]
    return ee, ee_ref


def _parallel(lib, kernels, threads: int):
    """Whole rollouts with compiled laws over the threads (``fj_run_batch``), in stretches of
    :data:`~flexarm.sim.kernel.CHUNK` samples (Ctrl-C acts between them); returns per rollout (samples done,
    status, failure) as :meth:`~flexarm.sim.kernel.Kernel.run`."""
    B, N = len(kernels), kernels[0].grid.N
    done, status, failure = [N] * B, ["ok"] * B, [None] * B
    handles = (ctypes.c_void_p * B)(*(kernel.loop.native.handle for kernel in kernels))
    codes = np.full(B, -1, dtype=np.intc)
    k_fail = np.zeros(B, dtype=np.int_)  # C long
    k0 = 0
    try:
        while k0 < N and np.any(codes == -1):
            k1 = min(k0 + CHUNK, N)
            lib.fj_run_batch(handles, B, k0, k1, codes.ctypes.data, k_fail.ctypes.data, threads)
            k0 = k1
    except KeyboardInterrupt:  # Ctrl-C between two stretches: keep what finished
        for b in range(B):
            if codes[b] == -1:
                done[b], status[b] = kernels[b].buffers.samples_done(), "interrupted"
        codes[:] = np.where(codes == -1, -3, codes)
    for b, kernel in enumerate(kernels):
        if codes[b] >= 0:
            k = int(k_fail[b])
            done[b], status[b], failure[b] = k + 1, "diverged", kernel.failure(int(codes[b]), k)
    return done, status, failure


def _lockstep(lib, kernels, ref_rows, threads: int, batched=None):
    """The batched loop: per sample every running kernel's :meth:`~flexarm.sim.kernel.Kernel.sample` (with
    ``batched``, the laws' :func:`~flexarm.protocols.batched_law` hook, one call for all from the second sample
    on: :func:`_batched_sample`), then one ``fj_advance_batch`` call for all (the plants bound to the kernels'
    buffers); returns per rollout (samples done, status, failure) as :meth:`~flexarm.sim.kernel.Kernel.run`,
    and the group's {thread count: samples} (``ThreadChoice.samples``)."""
    B, N = len(kernels), kernels[0].grid.N
    done, status, failure = [N] * B, ["ok"] * B, [None] * B
    active = list(range(B))
    handles = (ctypes.c_void_p * B)(*(kernel.loop.native.handle for kernel in kernels))
    codes = np.full(B, -1, dtype=np.intc)
    new_sample = tuple.__new__
    choice = ThreadChoice(threads)
    k = -1
    try:
        for k, row in enumerate(ref_rows):
            threads = choice.at(k)
            r = new_sample(ReferenceSample, row)
            if batched is not None and k > 0:
                _batched_sample(batched, [kernels[b] for b in active], k, r)
            else:
                for b in active:
                    kernels[b].sample(k, r)
            lib.fj_advance_batch(handles, len(active), k, codes.ctypes.data, threads)
            if np.any(codes[:len(active)] != -1):
                keep = []
                for i, b in enumerate(active):
                    if codes[i] == -1:
                        keep.append(b)
                        continue
                    done[b], status[b], failure[b] = k + 1, "diverged", kernels[b].failure(int(codes[i]), k)
                active = keep
                handles = (ctypes.c_void_p * max(len(active), 1))(*(kernels[b].loop.native.handle for b in active))
                codes[:] = -1
                if not active:
                    break
    except KeyboardInterrupt:  # Ctrl-C: keep the samples every running rollout finished
        for b in active:
            done[b], status[b] = max(k, 0), "interrupted"
    return done, status, failure, choice.samples


class ThreadChoice:
    """The thread count of the lockstep loop's plant steps, chosen by measurement, block by block.

    A lockstep sample ends in one barrier (``fj_advance_batch``): when another process holds one of the
    cores, the second thread waits for its time slice at every sample and the batch can fall to ~0.6 of the
    sequential runs (64 panda rollouts of a Python motor PD, 2 cores, one held: benchmarks/bench_batch.py).
    So the loop runs blocks of :attr:`BLOCK` samples and keeps the count of the lower measured wall time per
    sample: blocks 0 and 1 on one thread (block 0 holds the laws' resets and is not measured), block 2 on
    ``threads``, and later the count not in use again, :attr:`EVERY` blocks after the choice (the load of a
    shared machine changes). A measurement that has already taken :attr:`PACE` times the other count's pace
    after :attr:`FIRST` samples stops there (the rest of its block on the other count), so a loaded core
    costs a few samples per measurement, not a block; each time the count measured loses, the wait to the
    next measurement doubles, up to :attr:`LONGEST` blocks, and when it wins it is kept and the wait starts
    over. A count in use whose block turns out slower than the other's last pace gives way at once. Each
    rollout's arithmetic does not depend on the count: the same bits either way; ``samples`` counts the
    samples given to each count (the Results say it: ``meta["lockstep_threads"]``)."""

    BLOCK = 32  #: samples per block
    EVERY = 16  #: blocks from a choice to the next measurement of the count not in use
    LONGEST = 256  #: the longest wait [blocks] between two such measurements
    PACE = 1.5  #: a measurement stops once its samples took this many times the other count's pace ...
    FIRST = 4  #: ... after at least this many samples

    def __init__(self, threads: int):
        self.threads = int(threads)
        self.pace = {1: np.inf, self.threads: np.inf}  # wall time per sample [s], the last measured
        self.count = 1
        self.samples = {1: 0, self.threads: 0}  # samples handed to each count
        self._block, self._start, self._k0 = -1, 0.0, 0  # the block under way, its (remaining) stretch
        self._measuring = False  # the block under way measures the count not in use
        self._wait, self._next = self.EVERY, 2  # the block of the next measurement

    def _other(self, count: int) -> int:
        return 1 if count == self.threads else self.threads

    def at(self, k: int) -> int:
        """The thread count for sample k (the samples of a run in order, from 0)."""
        count = self._pick(k)
        self.samples[count] += 1
        return count

    def _pick(self, k: int) -> int:
        if self.threads == 1:
            return 1
        if k % self.BLOCK:
            if self._measuring and k - self._k0 >= self.FIRST:
                now = time.perf_counter()
                if now - self._start > self.PACE * self.pace[self._other(self.count)] * (k - self._k0):
                    self._settle(now, k)  # slower already: the rest of the block on the other count
            return self.count
        now = time.perf_counter()
        if self._block >= 1 and k > self._k0:
            if self._measuring:
                self._settle(now, k)
            else:
                self.pace[self.count] = (now - self._start) / (k - self._k0)
        self._block, self._start, self._k0 = k // self.BLOCK, now, k
        if self._block == self._next:
            self._measuring, self.count = True, self._other(self.count)
        elif self.pace[self._other(self.count)] < self.pace[self.count]:
            self.count = self._other(self.count)
        return self.count

    def _settle(self, now: float, k: int) -> None:
        """End the measurement of ``count`` at sample k: keep it when its pace beats the other's."""
        measured, other = self.count, self._other(self.count)
        self.pace[measured] = (now - self._start) / (k - self._k0)
        won = self.pace[measured] < self.pace[other]
        self._wait = self.EVERY if won else min(2 * self._wait, self.LONGEST)
        self._next = self._block + self._wait
        self._measuring, self.count = False, measured if won else other
        self._start, self._k0 = now, k


def _batched_sample(batched, kernels, k: int, r) -> None:
    """Sample k (> 0) of the running ``kernels`` (ideal sensors, no observer, no saturation) with one call of
    the laws' ``batched`` hook: the declared signals of the B state rows stacked into read-only (B, n) arrays
    (a2 the backward difference of v2, as :meth:`~flexarm.sim.kernel.Kernel.ideal_a2` row by row), the
    torques (B, n) written into each kernel's U[k]. ConfigError naming the law for a result of another
    shape."""
    loop = kernels[0].loop
    n, B = loop.n, len(kernels)
    X = np.stack([kernel.X[k] for kernel in kernels])
    X.flags.writeable = False
    cols = {"q1": X[:, :n], "v1": X[:, n:2 * n], "q2": X[:, 2 * n:3 * n], "v2": X[:, 3 * n:]}
    y = {}
    for sig in loop._ctl_keys:
        if sig == "a2":
            a2 = computed_acceleration(cols["v2"], np.stack([kernel.X[k - 1, 3 * n:] for kernel in kernels]),
                                       loop.T)
            a2.flags.writeable = False
            y[sig] = a2
        else:
            y[sig] = cols[sig]
    t = r[0]
    u = as_torque(batched([kernel.loop.controller for kernel in kernels], t, Measurement(t, y, loop.ctl_name), r),
                  loop.ctl_name)
    if u.shape != (B, n):
        raise ConfigError(f"{loop.ctl_name}.batched returned u of shape {u.shape}, expected ({B}, {n})")
    for kernel, row in zip(kernels, u, strict=True):
        kernel.U[k] = row
