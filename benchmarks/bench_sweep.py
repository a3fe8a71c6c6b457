"""Sweep throughput on a real LocalCluster with 1 and 2 worker processes (target: >= 1.7x on 2 cores).

Cluster start-up and the workers' first imports are excluded (a warm-up sweep runs first); each
timed sweep is 24 full SCARA-square runs (1.6 s simulated each) with mismatched models.

    python benchmarks/bench_sweep.py
"""

from __future__ import annotations

import time

from dask.distributed import Client, LocalCluster

from flexarm.scenarios.studies import square_mismatch
from flexarm.sweep import sweep, uniform_samples


def throughput(workers: int, samples) -> float:
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        sweep(square_mismatch, samples[:workers * 2], client=client, progress=False)  # warm-up
        t0 = time.perf_counter()
        table = sweep(square_mismatch, samples, client=client, progress=False)
        wall = time.perf_counter() - t0
    assert (table["status"] == "ok").all()
    return len(samples) / wall


if __name__ == "__main__":
    samples = uniform_samples(24, {"spread": (0.0, 0.5)}, seed=1, law="computed_torque")
    one = throughput(1, samples)
    two = throughput(2, samples)
    print(f"{'workers':>8s} {'runs/s':>8s} {'sim s / wall s':>15s}")
    print(f"{1:8d} {one:8.2f} {one * 1.6:15.2f}")
    print(f"{2:8d} {two:8.2f} {two * 1.6:15.2f}")
    print(f"speed-up 2 vs 1 worker: {two / one:.2f}x (target >= 1.7x)")
