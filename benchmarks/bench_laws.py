"""Per-sample cost of every registered law, default construction, on scara2 and the 7-DOF panda.

Run: ``python benchmarks/bench_laws.py [--rounds R] [--duration S] [--check]``.

For each arm (scara2 of the thesis; the panda with catalogue-sized drives, ``with_drives``) and each
registered law that has a default construction, the law the CLI runs: ``checked_law`` (the default
construction checked before the run, retuned to a lower bandwidth where the sampled-data check fails; the
status column says ``retuned``), rebuilt for each replay as ``registry.get(name).default(model,
sample_time=T, reference=ref, bandwidth=<the accepted one>)``. One closed-loop run of ``--duration`` s at
T = 1 ms with ideal sensors records the measurements the law sees; the law is then replayed on those measurements and
the run's reference samples ``--rounds`` times from a fresh construction (reset first, as the loop
does), and the median per-sample cost is reported [µs]. A law that diverges in the recording run is
replayed on the samples before the divergence (the status column says so).

The rounds are interleaved: every law's recording is made first, then each round replays every law once
(scara2's and the panda's in turn), so a slow spell of the machine (on the shared 2-core VM its speed
varies up to 2x from one minute to the next) lands on one replay of many laws, not on all the replays of
one; the median over the rounds then sets it aside. (Before, a law's replays ran back to back: one slow
spell of a few seconds could lift a law's median 1.5-1.8x while the other laws of the run were within goal.)

Goal 1 of the performance issue: every law <= 150 µs per sample on the panda and <= 60 µs on scara2
(``--check`` exits 1 when a law is above its goal with 10 % slack and lists the laws).
"""

from __future__ import annotations

import os

# Single-threaded BLAS for the whole run, set before numpy loads OpenBLAS (an inherited setting wins): the
# laws' constructions call LAPACK (the base map's pseudo-inverse, the designs' eigenvalues), after which
# OpenBLAS's worker threads spin for a few hundred ms; on two cores they preempt the timed loop for a
# scheduler tick now and then (1-2 % of the panda's samples took 4.2 ms, +40-80 µs on a law's mean), a
# cost of the thread pool, not of the law. A real-time loop runs with one BLAS thread for the same reason.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import sys
import time
import warnings
from typing import NamedTuple

import numpy as np
from tqdm import tqdm, trange

import flexarm as fa
from flexarm.analysis import checked_law
from flexarm.control import registry
from flexarm.flexjoint import thesis, with_drives
from flexarm.signals import ReferenceSample
from flexarm.sim.loop import measurement
from flexarm.sim.result import REF_KEYS
from flexarm.sim.sizing import one_blas_thread
from flexarm.trajectories import rest_to_rest

T = 0.001
#: goal 1 of the performance issue [µs per sample]
GOAL_US = {"scara2": 60.0, "panda": 150.0}


def arms():
    """(label, plant, reference) of the two benchmark arms."""
    scara = thesis.scara2()
    q0 = np.array([0.3, 0.9])
    yield "scara2", scara, rest_to_rest(q0, q0 + np.array([0.4, -0.5]), 1.0, order=9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDF damping notice of with_drives
        panda = with_drives(fa.load("panda"))
    q0 = np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8])
    yield "panda", panda, rest_to_rest(q0, q0 + np.array([0.3, -0.3, 0.3, -0.3, 0.3, -0.3, 0.3]), 1.0, order=9)


def recorded(plant, make_law, ref, duration: float):
    """(measurements, reference samples, status) of one closed-loop run of ``make_law()``."""
    res = fa.simulate(plant, make_law(), ref, sample_time=T, duration=duration, on_divergence="return")
    N = len(res.t)
    keys = sorted(make_law().measures)
    meas = [measurement(k * T, {s: res.y[s][k] for s in keys}, "replay") for k in range(N)]
    refs = [ReferenceSample(res.t[k], *(res.ref[key][k] for key in REF_KEYS),
                            None if res.ee_ref is None else res.ee_ref[k]) for k in range(N)]
    return meas, refs, res.status


def replay_us(make_law, meas, refs) -> float:
    """The mean per-sample cost [µs] of one fresh law replayed on the recording."""
    # (single-threaded BLAS also where OPENBLAS_NUM_THREADS came set from outside: see the top of the file)
    with one_blas_thread():
        law = make_law()
        law.reset(0.0, meas[0], refs[0])
        start = time.perf_counter()
        for k, (y, r) in enumerate(zip(meas, refs, strict=True)):
            law(k * T, y, r)
        return (time.perf_counter() - start) / len(meas) * 1e6


class Case(NamedTuple):
    """One (arm, law) of the table: its fresh construction and recording, or the error that stopped them."""

    arm: str
    spec: object
    make_law: object = None
    meas: list = ()
    refs: list = ()
    status: str = ""
    error: Exception | None = None


def prepared(duration: float) -> list[Case]:
    """Every registered law with a default construction on each benchmark arm: ``checked_law``, then one
    recorded run (a law that cannot be built or run here keeps its error, shown in the table)."""
    specs = [spec for spec in registry.specs() if spec.has_default]
    cases = []
    with tqdm(total=2 * len(specs), desc="recording", unit="law", file=sys.stderr, leave=False) as bar:
        for label, plant, ref in arms():
            for spec in specs:
                bar.set_postfix_str(f"{label} {spec.name}")
                try:
                    _, report = checked_law(spec.name, plant, sample_time=T, reference=ref)

                    def make_law(spec=spec, plant=plant, ref=ref, bandwidth=report.bandwidth):
                        return spec.default(plant, sample_time=T, reference=ref, bandwidth=bandwidth)

                    meas, refs, status = recorded(plant, make_law, ref, duration)
                    if report.retuned:
                        status = f"{status}, retuned"
                    cases.append(Case(label, spec, make_law, meas, refs, status))
                except Exception as exc:  # a default that cannot be built or run here: shown, not hidden
                    cases.append(Case(label, spec, error=exc))
                bar.update()
    return cases


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=11,
                        help="interleaved replay rounds (each: every law once, a fresh construction each)")
    parser.add_argument("--duration", type=float, default=0.5, help="recorded run [s] (1 kHz)")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 unless every law is within its goal (scara2 60 µs, panda 150 µs) + 10 %%")
    args = parser.parse_args(argv)
    cases = prepared(args.duration)
    runnable = [c for c in cases if c.error is None]
    costs = [[] for _ in runnable]
    for _ in trange(args.rounds, desc="replay rounds", file=sys.stderr, leave=False):
        for c, cost in zip(runnable, costs, strict=True):  # interleaved: each round replays every law once
            cost.append(replay_us(c.make_law, c.meas, c.refs))
    cost_of = {id(c): cost for c, cost in zip(runnable, costs, strict=True)}
    print(f"per-sample law cost, default constructions, T = {1e3 * T:g} ms, median of {args.rounds} interleaved "
          f"replays of a {args.duration:g} s run [µs] (min-max)\n")
    print(f"{'arm':8s} {'law':22s} {'family':8s} {'median':>8s} {'min-max':>17s} {'goal':>6s}  status")
    rows = []
    for c in cases:
        name, family, goal = c.spec.name, c.spec.family, GOAL_US[c.arm]
        if c.error is not None:
            print(f"{c.arm:8s} {name:22s} {family:8s} {'-':>8s} {'':>17s} {goal:6.0f}  "
                  f"{type(c.error).__name__}: {str(c.error)[:60]}")
            rows.append({"arm": c.arm, "law": name, "median_us": float("nan"), "status": "error"})
            continue
        cost = cost_of[id(c)]
        lo, med, hi = min(cost), statistics.median(cost), max(cost)
        rows.append({"arm": c.arm, "law": name, "median_us": med, "min_us": lo, "max_us": hi, "status": c.status})
        print(f"{c.arm:8s} {name:22s} {family:8s} {med:8.1f} {f'{lo:.1f}-{hi:.1f}':>17s} {goal:6.0f}  {c.status}")
    if args.check:
        over = [f"{r['arm']} {r['law']} {r['median_us']:.0f} µs" for r in rows
                if not r["median_us"] <= 1.1 * GOAL_US[r["arm"]]]
        print("\ncheck: " + ("above goal: " + ", ".join(over) if over else "every law within its goal"))
        if over:
            sys.exit(1)
    return rows


if __name__ == "__main__":
    main()
