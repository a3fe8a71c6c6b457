"""Per-sample compute time of the chapter-6 laws on the thesis SCARA and on a flexible panda.

    .venv/bin/python benchmarks/bench_ch6.py [--samples N] [--json]

Each law is called on the measurements of a short closed-loop run (the state along the reference); the
time is the wall time of the law's ``__call__`` only (no plant integration), median of 5 repeats.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from flexarm.control.hinf import FlexibleHinf, RigidH2, RigidHinf
from flexarm.control.hinf_design import h2_design, hinf_design
from flexarm.flexjoint import thesis
from flexarm.scenarios.baselines import flexible_panda
from flexarm.signals import Measurement
from flexarm.trajectories import cartesian_square, rest_to_rest


def robots():
    yield "scara2", thesis.scara2_nominal(), thesis.scara2_bounds(), cartesian_square(profile="smooth")
    plant, q0 = flexible_panda()
    ref = rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 1.5, order=9)
    bounds = {"rotor_inertia": 0.5 * plant.rotor_inertia, "motor_damping": 0.5 * plant.motor_damping,
              "stiffness": 0.2 * plant.stiffness}
    yield "panda", plant, bounds, ref


def laws(model, bounds):
    n = model.n
    d = hinf_design(0.2, 0.01, beta=(500.0, 10.0), n=n)
    yield "RigidH2 (6.2.12)", RigidH2(model, h2_design(0.01, beta=(500.0, 10.0), n=n))
    yield "RigidHinf (6.3.12)", RigidHinf(model, d)
    yield "FlexibleHinf link (6.4.6)", FlexibleHinf(model, d, kp=250.0, feedback="link", bounds=bounds)
    yield "FlexibleHinf motor (6.4.13)", FlexibleHinf(model, d, kp=25.0, feedback="motor", bounds=bounds)


def bench(samples: int) -> list[dict]:
    rows = []
    for robot, model, bounds, ref in robots():
        ts = np.linspace(0.0, ref.duration, samples)
        refs = [ref(float(t)) for t in ts]
        ys = []
        for r in refs:
            q2 = r.q + 1e-3
            ys.append(Measurement(r.t, {"q1": r.q + 1e-3, "v1": r.dq, "q2": q2, "v2": r.dq}))
        for name, law in laws(model, bounds):
            reps = []
            for _ in range(5):
                t0 = time.perf_counter()
                for y, r in zip(ys, refs, strict=True):
                    law(r.t, y, r)
                reps.append((time.perf_counter() - t0) / samples)
            rows.append({"robot": robot, "n": model.n, "law": name, "us_per_sample": 1e6 * float(np.median(reps))})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = bench(args.samples)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{'robot':8} {'n':>2}  {'law':30} {'µs/sample':>10}")
    for r in rows:
        print(f"{r['robot']:8} {r['n']:>2}  {r['law']:30} {r['us_per_sample']:>10.1f}")


if __name__ == "__main__":
    main()
