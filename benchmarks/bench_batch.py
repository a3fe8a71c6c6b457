"""64 rollouts in lockstep (``simulate_batch``) against 64 sequential ``simulate`` runs.

Run: ``python benchmarks/bench_batch.py [--rollouts B] [--rounds R]`` (also part of ``bench_perf.py``).

Cases: PD + gravity compensation at 1 kHz, RK4 1 ms, on scara2 (Cartesian square of 5.7) and on the
flexible panda (septic joint move), B plants with joint stiffness and rotor inertia spread over
±20 % (each rollout its own compiled plant). Columns: rollouts × simulated s per wall s of the B
sequential runs, of the batch on one thread and on two OpenMP threads (OMP_WAIT_POLICY=PASSIVE,
flexarm's default, and ACTIVE, measured in a child process since libgomp reads it once at load), the
speed-ups, and the largest state difference between the batch and the sequential runs (0: same bits).

Then Python laws in lockstep (:func:`python_laws`): the panda case with a motor PD that has no compiled kernel,
one law call per rollout and sample against one ``batched`` call per sample for all (the
:mod:`flexarm.protocols` hook), beside the sequential runs; the same bits every way (|Δx| column); as found and
with another process holding one core (the lockstep loop keeps 2 threads or 1, whichever its blocks of samples
measure faster: ``flexarm.sim.batch.ThreadChoice``), with goal 3's "never slower than sequential" verdicts
(10 % slack), which ``bench_perf.py --check`` counts.

Then the goal-3 table (:func:`goal3`, also what ``bench_perf.py --check`` uses): the panda case only,
``simulate_batch`` on 2 threads, B sequential ``simulate`` calls and native ``mujoco.rollout`` of the same
B plants on 2 threads (one MjData per thread; PD + gravity in the actuators, ``mujoco_anchor.NativeAnchor``),
the rounds of the three interleaved, median [min-max]; then the same with another process holding one core
(a Python busy loop), batch/sequential and batch/MuJoCo for both.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from flexarm.control import MotorPD, PDGravity
from flexarm.flexjoint import thesis
from flexarm.scenarios.baselines import flexible_panda
from flexarm.sim import simulate, simulate_batch
from flexarm.trajectories import cartesian_square, rest_to_rest

T = 0.001


def cases():
    scara = thesis.scara2()
    G = scara.gear_ratio
    yield "scara2 PD+g", scara, lambda p: PDGravity(p, kp=100.0 * G, kv=2.0 * G), cartesian_square(profile="literal")
    panda, q0 = flexible_panda()
    move = rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 1.5, order=7)
    yield "panda PD+g", panda, lambda p: PDGravity(p, kp=400.0, kv=60.0), move


def rollout_plants(plant, count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [plant.replace(stiffness=plant.stiffness * rng.uniform(0.8, 1.2, plant.n),
                          rotor_inertia=plant.rotor_inertia * rng.uniform(0.8, 1.2, plant.n)) for _ in range(count)]


def best(fn, rounds: int):
    walls, out = [], None
    for _ in range(rounds):
        start = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - start)
    return min(walls), out


def measure(rollouts: int, rounds: int, threads_only: int | None = None) -> list[dict]:
    return [measure_case(*case, rollouts, rounds, threads_only) for case in cases()]


def measure_case(name, plant, make, ref, rollouts: int, rounds: int, threads_only: int | None) -> dict:
    plants = rollout_plants(plant, rollouts)
    simulate(plants[0], make(plants[0]), ref, sample_time=T, duration=0.01)  # compiled step loaded
    row = {"name": name, "rollouts": rollouts, "sim_t": float(ref.duration)}

    def sequential():
        return [simulate(p, make(p), ref, sample_time=T) for p in plants]

    def batch(threads):
        return simulate_batch(plants, [make(p) for p in plants], ref, sample_time=T, threads=threads)

    if threads_only is None:
        row["seq"], seq = best(sequential, rounds)
    for threads in ((1, 2) if threads_only is None else (threads_only,)):
        row[f"batch{threads}"], res = best(lambda th=threads: batch(th), rounds)
        if threads_only is None:
            row[f"dx{threads}"] = max(float(np.abs(a.x - b.x).max()) for a, b in zip(res, seq, strict=True))
    return row


def column(work: float, seq: float, wall: float | None, width: int) -> str:
    return f"{work / wall:7.1f} ({seq / wall:4.2f}x)".rjust(width) if wall else " " * width


def active_wait(rollouts: int, rounds: int) -> list[dict] | None:
    """The two-thread batch with OMP_WAIT_POLICY=ACTIVE, in a child process."""
    env = {**os.environ, "OMP_WAIT_POLICY": "ACTIVE"}
    cmd = [sys.executable, __file__, "--rollouts", str(rollouts), "--rounds", str(rounds), "--child-threads", "2"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"(ACTIVE run failed: {proc.stderr[-300:]})")
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def spread(values) -> tuple[float, float, float]:
    """(median, min, max)."""
    return float(np.median(values)), float(np.min(values)), float(np.max(values))


@contextlib.contextmanager
def busy_core():
    """Another process holding one core for the block (a Python busy loop, ended by its own handle)."""
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.2)  # running before the timings start
        yield proc.pid
    finally:
        proc.terminate()
        proc.wait()


def goal3(rollouts: int = 64, rounds: int = 3, threads: int = 2) -> dict:
    """Goal 3 of the performance issue on the panda PD + gravity move (B rollouts, plants spread ±20 %):
    ``simulate_batch`` on ``threads`` threads against B sequential ``simulate`` calls and against native
    ``mujoco.rollout`` on ``threads`` threads (the law in the actuators, :class:`mujoco_anchor.NativeAnchor`),
    the rounds of the three interleaved; then the same with another process holding one core (the two
    cores of the benchmark machine are shared: "no added load" is the machine as found).

    Returns
    -------
    dict
        ``walls`` {"seq", "batch", "mujoco"} and ``loaded`` (same keys) of (median, min, max) wall times
        [s]; ``work`` rollouts x simulated s; ``dx`` the largest state difference batch - sequential;
        ``dev`` the largest link deviation native MuJoCo - flexarm [rad] (the sampling effect,
        ``mujoco_anchor.ANCHOR_TOLERANCE``); ``ok`` and ``verdicts``: batch >= 0.9 x native MuJoCo and
        batch >= 0.9 x sequential (the goal with 10 % slack), idle and loaded.
    """
    sys.path.insert(0, str(Path(__file__).parent))
    from mujoco_anchor import ANCHOR_TOLERANCE, NativeAnchor, link_deviation

    name, plant, make, ref = list(cases())[1]
    plants = rollout_plants(plant, rollouts)
    simulate(plants[0], make(plants[0]), ref, sample_time=T, duration=0.01)  # compiled step loaded
    seq = [simulate(p, make(p), ref, sample_time=T) for p in plants]
    substeps = seq[0].meta["substeps"]
    assert all(r.meta["substeps"] == substeps for r in seq), "one substep count for the MuJoCo models"
    anchor = NativeAnchor(plants, [make(p) for p in plants], ref, T, substeps, threads,
                          np.array([r.x[0] for r in seq]))
    anchor.run()  # warm
    X = anchor.states()
    dev = max(link_deviation(X[b], r) for b, r in enumerate(seq))
    paths = {"seq": lambda: [simulate(p, make(p), ref, sample_time=T) for p in plants],
             "batch": lambda: simulate_batch(plants, [make(p) for p in plants], ref, sample_time=T,
                                             threads=threads),
             "mujoco": anchor.run}

    def measure_rounds():
        walls = {k: [] for k in paths}
        out = None
        for _ in range(rounds):
            for k, fn in paths.items():
                if k == "mujoco":
                    walls[k].append(fn())
                    continue
                start = time.perf_counter()
                res = fn()
                walls[k].append(time.perf_counter() - start)
                if k == "batch":
                    out = res
        return {k: spread(v) for k, v in walls.items()}, out

    walls, res = measure_rounds()
    dx = max(float(np.abs(a.x - b.x).max()) for a, b in zip(res, seq, strict=True))
    with busy_core():
        loaded, _ = measure_rounds()
    anchor.close()
    verdicts = []
    for label, w in (("no added load", walls), ("one core held", loaded)):
        vs_mj, vs_seq = w["mujoco"][0] / w["batch"][0], w["seq"][0] / w["batch"][0]
        verdicts.append((f"{label}: batch/native MuJoCo {vs_mj:.2f}", vs_mj >= 0.9))
        verdicts.append((f"{label}: batch/sequential {vs_seq:.2f}", vs_seq >= 0.9))
    return {"name": name, "rollouts": rollouts, "threads": threads, "work": rollouts * float(ref.duration),
            "walls": walls, "loaded": loaded, "dx": dx, "dev": dev, "tolerance": ANCHOR_TOLERANCE,
            "substeps": substeps, "rounds": rounds, "verdicts": verdicts,
            "ok": all(ok for _, ok in verdicts) and dev <= ANCHOR_TOLERANCE}


def print_goal3(g: dict) -> None:
    """The goal-3 table of :func:`goal3`."""
    th, work = g["threads"], g["work"]
    print(f"\n{g['name']}: {g['rollouts']} rollouts, {th} threads, median of {g['rounds']} interleaved rounds "
          f"[min-max]: rollouts x simulated s per wall s (m = {g['substeps']})\n")
    head = (f"{'machine':16s} {'sequential':>20s} {f'simulate_batch {th} th':>20s} "
            f"{f'mujoco.rollout {th} th':>20s} {'batch/seq':>9s} {'batch/mj':>8s}")
    print(head)
    print("-" * len(head))
    for label, w in (("no added load", g["walls"]), ("one core held", g["loaded"])):
        cell = lambda k, w=w: f"{work / w[k][0]:.1f} [{work / w[k][2]:.1f}-{work / w[k][1]:.1f}]"  # noqa: E731
        print(f"{label:16s} {cell('seq'):>20s} {cell('batch'):>20s} {cell('mujoco'):>20s} "
              f"{w['seq'][0] / w['batch'][0]:9.2f} {w['mujoco'][0] / w['batch'][0]:8.2f}")
    print(f"|Δx| batch-sequential {g['dx']:.1e}; |Δq1| native MuJoCo-flexarm {g['dev']:.1e} rad "
          f"(tolerance {g['tolerance']:.1e}: the actuator PD is continuous, flexarm's sampled)")
    print("goal 3: " + "; ".join(f"{text} {'ok' if ok else 'BELOW'}" for text, ok in g["verdicts"]))


class PythonPD(MotorPD):
    """Motor PD run in Python (no compiled kernel): its inherited ``batched`` hook serves the lockstep loop."""

    def compiled(self):
        return None


class OneByOne(PythonPD):
    """The same law called once per rollout (its own ``__call__``, so the inherited ``batched`` is not used)."""

    def __call__(self, t, y, ref):
        return MotorPD.__call__(self, t, y, ref)


def python_laws(rollouts: int, rounds: int, threads: int = 2, loaded: bool = False) -> dict:
    """Best-of-``rounds`` walls [s] of the panda case with a Python motor PD: sequential ``simulate`` calls,
    ``simulate_batch`` with one law call per rollout and sample, and with one ``batched`` call per sample
    (the plant steps on ``threads`` OpenMP threads, the laws in Python on one; rounds interleaved), and the
    largest state difference to the sequential runs; with ``loaded`` another process holds one core
    (:func:`busy_core`) during the timed rounds."""
    panda, q0 = flexible_panda()
    ref = rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 1.5, order=7)
    plants = rollout_plants(panda, rollouts)
    kp, kv = 400.0 / panda.gear_ratio, 60.0 / panda.gear_ratio  # (MotorPD's gains are motor side: G K at the link)
    simulate(plants[0], PythonPD(plants[0], kp, kv), ref, sample_time=T, duration=0.01)
    paths = {"seq": lambda: [simulate(p, OneByOne(p, kp, kv), ref, sample_time=T) for p in plants],
             "one_by_one": lambda: simulate_batch(plants, [OneByOne(p, kp, kv) for p in plants], ref, sample_time=T,
                                                        threads=threads),
             "batched": lambda: simulate_batch(plants, [PythonPD(p, kp, kv) for p in plants], ref, sample_time=T,
                                              threads=threads)}
    walls = {name: [] for name in paths}
    out = {}
    with busy_core() if loaded else contextlib.nullcontext():
        for _ in range(rounds):
            for name, fn in paths.items():
                start = time.perf_counter()
                out[name] = fn()
                walls[name].append(time.perf_counter() - start)
    dx = max(float(np.abs(a.x - b.x).max()) for name in ("one_by_one", "batched")
             for a, b in zip(out[name], out["seq"], strict=True))
    return {"rollouts": rollouts, "threads": threads, "sim_t": float(ref.duration), "dx": dx, "loaded": loaded,
            **{k: min(v) for k, v in walls.items()}}


def print_python_laws(*results: dict) -> None:
    r = results[0]
    print(f"\nPython motor PD (no compiled kernel), panda, {r['rollouts']} rollouts, {r['threads']} threads, "
          f"best of the rounds: rollouts x simulated s per wall s (speed-up over sequential)")
    for r in results:
        work = r["rollouts"] * r["sim_t"]
        one, batched = column(work, r["seq"], r["one_by_one"], 16), column(work, r["seq"], r["batched"], 16)
        label = "one core held" if r["loaded"] else "no added load"
        print(f"  {label:14s} sequential {work / r['seq']:.1f}   lockstep, a call per rollout {one}   lockstep, "
              f"one batched call {batched}   |Δx| {r['dx']:.1e}")


def python_law_verdicts(*results: dict) -> list[tuple[str, bool]]:
    """Goal 3's "never slower than sequential" for the lockstep loop of Python laws, with 10 % slack: both
    lockstep columns >= 0.9 x the sequential runs, idle and with a core held, and the same states."""
    out = []
    for r in results:
        label = "one core held" if r["loaded"] else "no added load"
        for key, what in (("one_by_one", "a call per rollout"), ("batched", "one batched call")):
            ratio = r["seq"] / r[key]
            out.append((f"{label}: Python-law lockstep ({what})/sequential {ratio:.2f}", ratio >= 0.9))
        out.append((f"{label}: Python-law lockstep |Δx| {r['dx']:.1e} = 0", r["dx"] == 0.0))
    return out


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=3, help="timed runs per column (best is kept)")
    parser.add_argument("--no-goal3", action="store_true", help="skip the native MuJoCo / loaded-core table")
    parser.add_argument("--child-threads", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child_threads is not None:
        print(json.dumps(measure(args.rollouts, args.rounds, args.child_threads)))
        return []
    rows = measure(args.rollouts, args.rounds)
    active = active_wait(args.rollouts, args.rounds) or [{} for _ in rows]
    print(f"{args.rollouts} rollouts, best of {args.rounds}: rollouts x simulated s per wall s (speed-up over "
          f"sequential)\n")
    head = (f"{'case':14s} {'sequential':>10s} {'batch 1 thread':>16s} {'batch 2 threads':>16s} "
            f"{'2 threads ACTIVE':>17s} {'|Δx| batch-seq':>14s}")
    print(head)
    print("-" * len(head))
    for r, a in zip(rows, active, strict=True):
        work, seq = r["rollouts"] * r["sim_t"], r["seq"]
        print(f"{r['name']:14s} {work / seq:10.1f} {column(work, seq, r['batch1'], 16)} "
              f"{column(work, seq, r['batch2'], 16)} {column(work, seq, a.get('batch2'), 17)} "
              f"{max(r['dx1'], r['dx2']):14.1e}")
    python = [python_laws(args.rollouts, args.rounds), python_laws(args.rollouts, args.rounds, loaded=True)]
    print_python_laws(*python)
    verdicts = python_law_verdicts(*python)
    print("goal 3 (Python laws): " + "; ".join(f"{text} {'ok' if ok else 'BELOW'}" for text, ok in verdicts))
    if not args.no_goal3:
        print_goal3(goal3(args.rollouts, args.rounds))
    return {"rows": rows, "python_laws": python, "verdicts": verdicts}


if __name__ == "__main__":
    main()
