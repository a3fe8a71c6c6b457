"""Real-time factor of ``flexarm.simulate`` and how much of it is Pinocchio.

Run: ``python benchmarks/bench_sim.py [--rounds R] [--no-profile]``.

Cases: PD + gravity compensation (``PDGravity``, Tomei 1991) at 1 kHz control (T = 1 ms), ideal sensors,
  * scara2 (Table 2.2) on the 1.6 s Cartesian square of 5.7, link-level gains G·Kp = G·100, G·Kv = G·2;
  * the flexible panda (joint modes from 60 rad/s) on the 1.5 s septic move of ``demo.panda_pd_gravity``.

Real-time factor = simulated time / wall time of the whole ``simulate`` call (best of R runs).

Pinocchio share, counted not sampled: the plant integration makes samples × substeps × 4 ABA calls (RK4,
one per stage), and the law makes per sample one ``computeGeneralizedGravity`` and one
``computeGeneralizedGravityDerivatives`` (what ``PDGravity`` calls; a CRBA is timed for comparison, the
law does not call it). Each call's cost is measured with ``timeit`` (best of R) in this process on a
configuration of the run, then multiplied by the call count. The end-point kinematics that ``simulate``
computes for the Result (two forward kinematics per sample) are counted in the same way. Everything
else is Python overhead: the profile (cProfile, one run, top 10 by tottime) shows where it goes.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time
import timeit

import numpy as np
import pinocchio as pin

from flexarm.control import PDGravity
from flexarm.flexjoint import thesis
from flexarm.scenarios.baselines import flexible_panda
from flexarm.sim import simulate
from flexarm.trajectories import cartesian_square, rest_to_rest

T = 0.001


def cases():
    scara = thesis.scara2()
    G = scara.gear_ratio
    yield "scara2", scara, PDGravity(scara, kp=100.0 * G, kv=2.0 * G), cartesian_square(profile="literal")
    panda, q0 = flexible_panda()
    ref = rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 1.5, order=7)
    yield "panda (flexible)", panda, PDGravity(panda, kp=400.0, kv=60.0), ref


def best_us(fn, rounds: int) -> float:
    """Best-of-``rounds`` µs per call (each round a ~10 ms timeit loop)."""
    timer = timeit.Timer(fn)
    n, elapsed = timer.autorange()
    number = max(1, int(n * 0.01 / elapsed))
    return min(timer.timeit(number) / number for _ in range(rounds)) * 1e6


def pinocchio_costs(plant, q, rounds: int) -> dict[str, float]:
    """µs per call of the Pinocchio functions the run makes, on the run's own model, at q."""
    model, data = plant.arm.model, plant.arm.model.createData()
    rng = np.random.default_rng(0)
    v, tau = 0.1 * rng.standard_normal(plant.n), rng.standard_normal(plant.n)
    fid = model.getFrameId(plant.arm.ee_frame) if plant.arm.ee_frame else model.nframes - 1

    def fk():
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, fid)

    return {
        "aba": best_us(lambda: pin.aba(model, data, q, v, tau), rounds),
        "gravity": best_us(lambda: pin.computeGeneralizedGravity(model, data, q), rounds),
        "gravity_derivatives": best_us(lambda: pin.computeGeneralizedGravityDerivatives(model, data, q), rounds),
        "crba": best_us(lambda: pin.crba(model, data, q), rounds),
        "fk": best_us(fk, rounds),
    }


def run_case(name, plant, law, ref, rounds: int) -> dict:
    walls = []
    for _ in range(rounds):
        start = time.perf_counter()
        res = simulate(plant, law, ref, sample_time=T)
        walls.append(time.perf_counter() - start)
    assert res.status == "ok", res.status
    wall = min(walls)
    samples, substeps = len(res.t), res.meta["substeps"]
    steps = samples - 1  # the plant is advanced between samples
    cost = pinocchio_costs(plant, ref(0.5 * ref.duration).q, rounds=max(5, rounds * 3))
    aba_calls = steps * substeps * 4
    t_aba = aba_calls * cost["aba"] * 1e-6
    t_law = samples * (cost["gravity"] + cost["gravity_derivatives"]) * 1e-6
    t_fk = 2 * samples * cost["fk"] * 1e-6
    pin_total = t_aba + t_law + t_fk
    return {
        "name": name, "n": plant.n, "samples": samples, "substeps": substeps,
        "fastest_mode": res.meta["fastest_mode"], "simulated": float(res.t[-1]), "wall": wall,
        "rtf": float(res.t[-1]) / wall, "aba_calls": aba_calls, "cost": cost, "t_aba": t_aba, "t_law": t_law,
        "t_fk": t_fk, "pin_total": pin_total, "max_e": max(res.metrics()["max_link_error_deg"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="timed runs per case (best is kept)")
    parser.add_argument("--no-profile", action="store_true", help="skip the cProfile listing")
    args = parser.parse_args()

    rows = [run_case(*case, rounds=args.rounds) for case in cases()]
    print(f"simulate, PD + gravity compensation, T = {1e3 * T:g} ms, ideal sensors (best of {args.rounds} runs)\n")
    head = (f"{'case':18s} {'n':>2s} {'samples':>7s} {'substeps':>8s} {'|λ|max [1/s]':>12s} {'sim [s]':>7s} "
            f"{'wall [s]':>8s} {'RT factor':>9s} {'ABA calls':>9s} {'ABA [µs]':>8s} {'g+dg [µs]':>9s} "
            f"{'pin [s]':>7s} {'pin/wall':>8s} {'wall/pin':>8s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        c = r["cost"]
        print(f"{r['name']:18s} {r['n']:2d} {r['samples']:7d} {r['substeps']:8d} {r['fastest_mode']:12.1f} "
              f"{r['simulated']:7.3f} {r['wall']:8.3f} {r['rtf']:9.2f} {r['aba_calls']:9d} {c['aba']:8.2f} "
              f"{c['gravity'] + c['gravity_derivatives']:9.2f} {r['pin_total']:7.3f} "
              f"{r['pin_total'] / r['wall']:8.1%} {r['wall'] / r['pin_total']:8.1f}")
    print("\nPinocchio time split (counted calls × timeit cost per call):")
    for r in rows:
        c = r["cost"]
        print(f"  {r['name']:18s} ABA {r['t_aba']:.4f} s ({r['aba_calls']} × {c['aba']:.2f} µs), "
              f"law gravity + derivatives {r['t_law']:.4f} s ({r['samples']} × ({c['gravity']:.2f} + "
              f"{c['gravity_derivatives']:.2f}) µs), result FK {r['t_fk']:.4f} s (2 × {r['samples']} × "
              f"{c['fk']:.2f} µs); CRBA (not called) {c['crba']:.2f} µs; max link error {r['max_e']:.3f} deg")
    if args.no_profile:
        return
    for name, plant, law, ref in cases():
        prof = cProfile.Profile()
        prof.enable()
        simulate(plant, law, ref, sample_time=T)
        prof.disable()
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(10)
        text = buf.getvalue()
        start = text.find("   ncalls")
        print(f"\ncProfile of one run, {name}: top 10 by tottime (profiling inflates Python-heavy lines)")
        print(text[start:].rstrip())


if __name__ == "__main__":
    main()
