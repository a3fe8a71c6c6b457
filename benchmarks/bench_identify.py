"""Time of each identification estimator on 60 s of 1 kHz data of a 7-DOF arm (panda with its default drives).

Run: ``.venv/bin/python benchmarks/bench_identify.py [--duration 60] [--robot panda] [--repeat 1]``, or
``--route frequency [--configurations 2]`` for the motor-side-only route (:mod:`flexarm.identify.frequency`:
the multisine experiments at held poses, then :func:`flexarm.identify.frequency_fit` with the link inertia given
and fitted; per-joint errors of Ks and Jm).

The data set is a simulated experiment (:func:`flexarm.identify.run_experiment`: a random Fourier excitation of 3
harmonics of 0.2 Hz repeated over the duration, PD + gravity, realistic sensing: 2^17 / 2^20-count encoders,
motor-torque noise 0.2 % of the effort limit). Each estimator is timed from the raw data set (filtering,
differentiation and decimation included: 1 kHz -> 100 Hz after the 10 Hz zero-phase low-pass), and its largest
relative error on Ks, Jm and the base parameters is printed next to the time.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import flexarm
from flexarm.flexjoint import with_drives
from flexarm.identify import drive_ls, flexible_ls, link_ls, physical_ls, random_excitation, relative_errors
from flexarm.identify.experiment import run_experiment


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of 1 kHz data")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--route", choices=("time", "frequency"), default="time")
    ap.add_argument("--configurations", type=int, default=2, help="frequency route: poses")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = with_drives(flexarm.load(args.robot))
    if args.route == "frequency":
        frequency_route(plant, args.configurations)
        return
    ref = random_excitation(plant.arm, plant=plant, harmonics=3, seed=0, periods=args.duration * 0.2)
    t0 = time.perf_counter()
    data = run_experiment(plant, ref, sample_time=1e-3)
    print(f"{plant.arm.name}: n = {plant.n}, {data.N} samples ({data.duration:.0f} s at 1 kHz), simulated in "
          f"{time.perf_counter() - t0:.1f} s; {plant.arm.base_parameters().size} base parameters")
    truth = data.meta["truth"]
    ks = drive_ls(data).stiffness
    cases = (("IDIM-LS (flexible_ls)", lambda: flexible_ls(data, plant.arm, method="ls")),
             ("IDIM-WLS (flexible_ls)", lambda: flexible_ls(data, plant.arm, method="wls")),
             ("physically consistent (physical_ls)", lambda: physical_ls(data, plant.arm)),
             ("motor side per joint (drive_ls)", lambda: drive_ls(data)),
             ("rigid link side (link_ls, Ks given)", lambda: link_ls(data, plant.arm, stiffness=ks)))
    head = f"{'estimator':38s} {'time [s]':>9s} {'max err Ks':>11s} {'max err Jm':>11s} {'max err pi_b':>13s}"
    print(head)
    print("-" * len(head))
    for name, fn in cases:
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            est = fn()
            times.append(time.perf_counter() - t0)
        err = relative_errors(est, truth)
        cells = [f"{max(err[g]):.2e}" if g in err else "-" for g in ("stiffness", "rotor_inertia", "base_parameters")]
        print(f"{name:38s} {np.min(times):9.2f} {cells[0]:>11s} {cells[1]:>11s} {cells[2]:>13s}")


def frequency_route(plant, count: int) -> None:
    """Time and errors of the frequency route (realistic sensing, default multisine) on ``count`` poses."""
    from flexarm.identify import frequency_fit, frequency_response, run_frequency_experiment
    from flexarm.identify.frequency import default_configurations

    t0 = time.perf_counter()
    data = run_frequency_experiment(plant, default_configurations(plant.arm, count))
    responses = [frequency_response(d) for d in data]
    print(f"{plant.arm.name}: n = {plant.n}, {count} poses x {data[0].duration:.0f} s at 1 kHz simulated in "
          f"{time.perf_counter() - t0:.1f} s; {sum(len(r.frequency) for r in responses)} lines")
    for inertia in ("given", "fit"):
        t0 = time.perf_counter()
        est = frequency_fit(data, plant.arm, inertia=inertia, responses=responses)
        dt = time.perf_counter() - t0
        err = relative_errors(est, data[0].meta["truth"])
        print(f"inertia={inertia:5s} {dt:7.2f} s  Ks err " + " ".join(f"{x:.1e}" for x in err["stiffness"])
              + "  Jm err " + " ".join(f"{x:.1e}" for x in err["rotor_inertia"]))


if __name__ == "__main__":
    main()
