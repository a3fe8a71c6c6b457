"""Per-sample compute time of the chapter 3 and 4 laws on a 7-DOF flexible panda (target: well under 1 ms).

Each law is called on 2000 consecutive samples of a joint move (state near the reference, small
offsets), after 50 warm-up calls; the figures are the median, mean and 99th percentile of the wall time
of one ``law(t, y, ref)`` call (Lyapunov-function logging included, the simulator excluded; the p99 is
sensitive to other load on the machine).

    python benchmarks/bench_ch34.py
"""

from __future__ import annotations

import time

import numpy as np

from flexarm.control.adaptive import AdaptiveController
from flexarm.control.robust import RobustController
from flexarm.scenarios.baselines import flexible_panda
from flexarm.signals import Measurement
from flexarm.trajectories import rest_to_rest

T = 0.0005
SAMPLES, WARMUP = 2000, 50


def laws(plant, q0):
    model = plant.perturbed({"link_inertia": -0.5})
    kd1 = 30.0 * np.diag(plant.arm.M(q0))
    common = {"sample_time": T, "lam": 10.0, "kd1": kd1, "kd2": 20.0}
    rel = {"stiffness": 0.5, "link": 0.5}
    for mode in ("digital", "analytic"):
        yield f"AdaptiveController ({mode})", AdaptiveController(
            model, unknown=("stiffness", "link"), adaptation_gain=1.0, derivatives=mode, truth=plant, **common)
        yield f"RobustController ({mode})", RobustController(
            model, relative_bounds=rel, gamma1=10.0, derivatives=mode, truth=plant, **common)


def per_sample(law, ref, rng) -> np.ndarray:
    times = []
    for k in range(SAMPLES + WARMUP):
        t = k * T
        r = ref(t)
        y = Measurement(t, {"q1": r.q + 1e-3 * rng.standard_normal(r.q.size),
                            "v1": r.dq + 1e-2 * rng.standard_normal(r.q.size),
                            "q2": r.q + 2e-3 * rng.standard_normal(r.q.size),
                            "v2": r.dq + 1e-2 * rng.standard_normal(r.q.size)})
        if k == 0:
            law.reset(t, y, r)
        t0 = time.perf_counter()
        law(t, y, r)
        times.append(time.perf_counter() - t0)
    return np.array(times[WARMUP:])


def main() -> dict:
    plant, q0 = flexible_panda()
    ref = rest_to_rest(q0, q0 + 0.3, 1.0, order=7)
    rng = np.random.default_rng(0)
    out = {}
    print(f"{'law on flexible panda (7 DOF)':36s} {'median [ms]':>12s} {'mean [ms]':>10s} {'p99 [ms]':>10s}")
    for name, law in laws(plant, q0):
        dt = per_sample(law, ref, rng)
        out[name] = (float(np.median(dt)), float(dt.mean()), float(np.percentile(dt, 99)))
        print(f"{name:36s} {1e3 * out[name][0]:12.3f} {1e3 * out[name][1]:10.3f} {1e3 * out[name][2]:10.3f}")
    return out


if __name__ == "__main__":
    main()
