"""flexarm ``simulate`` against its own Pinocchio-call floor and against the same plant stepped by MuJoCo.

Run: ``python benchmarks/bench_perf.py [--rounds R] [--quick] [--check]`` (MuJoCo: ``pip install -e ".[bench]"``;
without it the MuJoCo columns are left empty).

Cases (ideal sensors, one rollout each, R rounds with the paths interleaved, median [min-max]; RK4 at the
step ``simulate`` picks, 1 kHz control):
  * PD + gravity compensation (``PDGravity``) on scara2 (Cartesian square of 5.7) and on the flexible
    panda (septic joint move of ``bench_sim``);
  * the chapter 5 motor-only sliding-observer law (``ch5.working_law``, ObserverTracking) on scara2;
  * the rigid chapter 6 H∞ law's default (``RigidHinf.default``, link feedback) on the flexible panda: a
    compiled loop kernel (``rigid_hinf``), so "RTF compiled" is the whole rollout in C, its logged s included;
  * the chapter 3 adaptive law (``AdaptiveController``, link + motor feedback) on the flexible panda.

Columns:
  * RTF py / RTF compiled: real-time factor (simulated s / wall s of the whole ``simulate`` call) with the
    Python plant step (``FLEXARM_NATIVE=0``) and with the compiled one (default);
  * RTF mujoco-py: the same plant modelled in MuJoCo (per joint two coincident hinges: rotor hinge with
    armature Jm and damping Dm, deflection hinge with stiffness Ks, link damping D through a fixed
    tendon over both), RK4 at the same step, stepped from Python with the same law (reference
    tabulated in the timing, the law gets the same Measurement/ReferenceSample objects, built the same
    way). Before timing, MuJoCo is driven open loop by flexarm's torque sequence from the same initial
    state and its state must match flexarm's to 1e-6 (the ``|Δx| mj open`` column);
  * RTF mujoco native (PD + gravity only): the anchor without Python in the loop (:class:`NativeAnchor`):
    the motor PD in MuJoCo ``general`` actuators, the law's reference part K_p q2d + K_v q̇2d + G(q1d)
    (PDGravity compensates gravity at the desired link angle: a function of time only) as the control
    sequence, one ``mujoco.rollout`` call per run, RK4 at flexarm's step. The wall time is the rollout
    call alone (model compile, control tabulation and thread pool outside it: the strictest anchor). Its
    PD acts continuously where flexarm's law is sampled and held, so the responses differ by the
    sampling: ``|Δq1| anchor`` must be within :data:`ANCHOR_TOLERANCE`, and its ratio at T and T/2 is ~2
    (first order in T: the sampling, not a model difference); ``anchor ff tab. ms`` is the tabulation
    of its control sequence by the law (Python, not in the timing);
  * comp./native: median over the rounds of (native MuJoCo wall / compiled flexarm wall), goal 2;
  * floor: the Pinocchio-call floor of the flexarm run: every Pinocchio call the run makes (counted by
    wrapping the ``pinocchio`` functions for one run; the compiled step's ABA and end-point kinematics
    counted by formula: samples x substeps x 4 ABA; one FK per sample for the end point, one more
    when the reference has no desired end point of its own) x its per-call cost measured here
    with timeit on the arguments of the run (best of R);
  * law µs: per-sample cost of the law (replayed on the run's own measurements, mean of one pass).

What the flexarm wall time holds and MuJoCo's does not: tabulating the reference is in flexarm's and in
mujoco-py's; sizing the RK4 step from the plant's modes, the end-point kinematics of the Result and the
logging of the law's internals are flexarm's only (the MuJoCo models are built before their timing).

Then (not with ``--quick``): the set-up table (step sizing by all eigenvalues with one and with the
BLAS's own threads, and by the bound that ``simulate`` uses now, :mod:`flexarm.sim.sizing`), the
lockstep table of ``bench_batch.py``, its goal-3 table (64 panda rollouts: ``simulate_batch`` on 2 threads,
64 sequential ``simulate`` calls and native ``mujoco.rollout`` on 2 threads, interleaved, then with another
process holding one core) and the per-law table of ``bench_laws.py`` (every registered law, scara2 and panda).

``--check`` (goals 1-3 of the performance issue, 10 % slack, all measured in this one run): exit 0 only
when every law is within 1.1 x its goal (``bench_laws --check``), compiled flexarm's RTF >= 0.9 x native
MuJoCo's on both PD + gravity cases (and the anchor within its tolerance), the 2-thread batch
>= 0.9 x native ``mujoco.rollout`` on 2 threads and >= 0.9 x sequential, without and with a core loaded, and the
lockstep batch of a Python law >= 0.9 x sequential, without and with a core loaded (``bench_batch.py``).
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
import contextlib
import functools
import sys
import time
import timeit
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

import flexarm as fa
import flexarm.scenarios.ch3 as ch3
import flexarm.scenarios.ch5 as c5
from flexarm.control import PDGravity
from flexarm.control.hinf import RigidHinf
from flexarm.flexjoint import thesis, with_drives
from flexarm.scenarios.baselines import flexible_panda, serial_chain
from flexarm.signals import ReferenceSample
from flexarm.sim import simulate
from flexarm.sim.loop import measurement
from flexarm.sim.result import REF_KEYS
from flexarm.trajectories import cartesian_square, rest_to_rest
from mujoco_anchor import ANCHOR_TOLERANCE, MujocoTwin, NativeAnchor, link_deviation

T = 0.001


def cases(quick: bool = False):
    """(name, plant, law factory, reference, sample time)."""
    scara = thesis.scara2()
    G = scara.gear_ratio
    square = cartesian_square(profile="literal")
    yield "scara2 PD+g", scara, lambda: PDGravity(scara, kp=100.0 * G, kv=2.0 * G), square, T
    panda, q0 = flexible_panda()
    move = rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 1.5, order=7)
    yield "panda PD+g", panda, lambda: PDGravity(panda, kp=400.0, kv=60.0), move, T
    if quick:
        return
    yield "scara2 ch5 obs", scara, lambda: c5.working_law(scara, sample_time=T), square, T
    # the rigid chapter-6 H∞ law's default (link feedback), a compiled loop kernel since this round
    yield "panda ch6 H∞", panda, lambda: RigidHinf.default(panda, sample_time=T, reference=move), move, T
    # the ch. 3 panda scenario as the project defines it (``ch3.panda_adaptive``: 0.5 ms; at 1 ms this law
    # diverges), one round trip
    sc = ch3.panda(True, repetitions=1)
    T3 = sc.settings["sample_time"]
    yield "panda ch3 adapt", sc.plant, lambda: ch3.panda(True, repetitions=1).controller, sc.reference, T3


@contextlib.contextmanager
def native(on: bool):
    old = os.environ.get("FLEXARM_NATIVE")
    os.environ["FLEXARM_NATIVE"] = "1" if on else "0"
    try:
        yield
    finally:
        if old is None:
            del os.environ["FLEXARM_NATIVE"]
        else:
            os.environ["FLEXARM_NATIVE"] = old


def best_us(fn, rounds: int) -> float:
    timer = timeit.Timer(fn)
    n, elapsed = timer.autorange()
    number = max(1, int(n * 0.01 / elapsed))
    return min(timer.timeit(number) / number for _ in range(rounds)) * 1e6


# ----------------------------------------------------------------------------- the Pinocchio floor
@contextlib.contextmanager
def count_pinocchio_calls():
    """Wrap every Boost.Python function of the ``pinocchio`` module: {name: [calls, first args]}."""
    counts: dict[str, list] = {}
    saved = {}
    for name in dir(pin):
        fn = getattr(pin, name)
        if type(fn).__name__ != "function" or not callable(fn) or name.startswith("_"):
            continue
        if type(fn).__module__ != "Boost.Python":
            continue

        def wrapper(*args, __fn=fn, __name=name, **kw):
            entry = counts.get(__name)
            if entry is None:
                counts[__name] = [1, [a.copy() if isinstance(a, np.ndarray) else a for a in args], kw]
            else:
                entry[0] += 1
            return __fn(*args, **kw)
        saved[name] = fn
        setattr(pin, name, functools.wraps(fn)(wrapper) if hasattr(fn, "__name__") else wrapper)
    try:
        yield counts
    finally:
        for name, fn in saved.items():
            setattr(pin, name, fn)


def floor(plant, make_law, ref, res, T: float, rounds: int) -> tuple[float, dict]:
    """Seconds of Pinocchio calls of one flexarm run (see module docstring) and the per-function split."""
    law = make_law()
    with native(True), count_pinocchio_calls() as counts:
        simulate(plant, law, ref, sample_time=T)
    fns = {name: (calls, functools.partial(getattr(pin, name), *args, **kw))
           for name, (calls, args, kw) in counts.items()}
    model, data, n = plant.arm.model, plant.arm.model.createData(), plant.n
    q, v, tau = res.x[len(res.t) // 2, :n].copy(), res.x[len(res.t) // 2, n:2 * n].copy(), res.u[len(res.t) // 2].copy()
    fid = plant.arm._ee

    def fk():
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, fid)

    samples = len(res.t)
    fns["aba (plant)"] = ((samples - 1) * res.meta["substeps"] * 4, lambda: pin.aba(model, data, q, v, tau))
    fk_per_sample = 1 if "x" in ref.sample(res.t[:1]) else 2  # simulate tabulates x when it has one
    fns["fk (result)"] = (fk_per_sample * samples, fk)
    split = {name: (calls, calls * best_us(fn, rounds) * 1e-6) for name, (calls, fn) in fns.items()}
    return sum(s for _, s in split.values()), split


# ----------------------------------------------------------------------------- MuJoCo twin
def law_cost_us(make_law, ref, res, T: float) -> float:
    """Mean per-sample cost of the law replayed on the run's own measurements and reference."""
    law = make_law()
    keys = sorted(law.measures)
    N = len(res.t)
    meas = [measurement(k * T, {s: res.y[s][k] for s in keys}, "replay") for k in range(N)]
    refs = [ReferenceSample(res.t[k], *(res.ref[key][k] for key in REF_KEYS),
                            None if res.ee_ref is None else res.ee_ref[k]) for k in range(N)]
    law.reset(0.0, meas[0], refs[0])
    start = time.perf_counter()
    for k in range(N):
        law(k * T, meas[k], refs[k])
    return (time.perf_counter() - start) / N * 1e6


def spread(values) -> tuple[float, float, float]:
    """(median, min, max)."""
    return float(np.median(values)), float(np.min(values)), float(np.max(values))


def anchor_deviation(plant, make_law, ref, T: float) -> tuple[float, float]:
    """(max link deviation native MuJoCo - flexarm [rad] at T, that at T / T/2): the sampling check."""
    devs = []
    for Ti in (T, T / 2):
        res = simulate(plant, make_law(), ref, sample_time=Ti)
        anchor = NativeAnchor([plant], [make_law()], ref, Ti, res.meta["substeps"], 0, res.x[0])
        anchor.run()
        devs.append(link_deviation(anchor.states()[0], res))
        anchor.close()
    return devs[0], devs[0] / devs[1]


def run_case(name, plant, make_law, ref, T: float, rounds: int, with_mujoco: bool) -> dict:
    """One case: the rounds of the four paths interleaved (py, compiled, MuJoCo from Python, native MuJoCo,
    py, ...), so that a slow spell of the machine hits all of them; medians and spreads are kept."""
    row = {"name": name, "T": T}

    def timed_simulate(on: bool):
        with native(on):
            law = make_law()
            start = time.perf_counter()
            res = simulate(plant, law, ref, sample_time=T)
            return time.perf_counter() - start, res

    row["py"], row["native"] = timed_simulate(False)[1], timed_simulate(True)[1]  # warm: twin built, MuJoCo ready
    res = row["native"]
    assert res.status == "ok" and row["py"].status == "ok", (name, res.status)
    twin = anchor = None
    if with_mujoco:
        twin = MujocoTwin(plant, T, res.meta["substeps"])
        X_open = twin.open_loop(res.x[0], res.u)
        row["dx_open"] = float(np.abs(X_open - res.x).max())
        assert row["dx_open"] < 1e-6, f"{name}: MuJoCo twin differs from flexarm by {row['dx_open']:.3g}"
        if isinstance(make_law(), PDGravity):
            anchor = NativeAnchor([plant], [make_law()], ref, T, res.meta["substeps"], 0, res.x[0])
            anchor.run()  # warm
    walls: dict[str, list[float]] = {"py": [], "native": [], "mujoco": [], "anchor": []}
    for _ in range(rounds):
        walls["py"].append(timed_simulate(False)[0])
        walls["native"].append(timed_simulate(True)[0])
        if twin is not None:
            wall, X_mj = twin.closed_loop(make_law(), ref, res.x[0], len(res.t))
            walls["mujoco"].append(wall)
            row["dx_closed"] = float(np.abs(X_mj - res.x).max())
        if anchor is not None:
            walls["anchor"].append(anchor.run())
    sim_t = float(res.t[-1])
    for path, w in walls.items():
        if w:
            row[f"wall_{path}"] = spread(w)
            row[f"rtf_{path}"] = spread([sim_t / x for x in w])
    if anchor is not None:
        row["ff_ms"] = 1e3 * anchor.ff_wall
        row["dev_anchor"] = link_deviation(anchor.states()[0], res)
        anchor.close()
        row["dev_anchor_T"], row["dev_ratio"] = anchor_deviation(plant, make_law, ref, T)
        # compiled flexarm against native MuJoCo per round (same spell of the machine)
        row["vs_anchor"] = spread([a / b for a, b in zip(walls["anchor"], walls["native"], strict=True)])
    row["same"] = float(np.abs(row["py"].x - res.x).max())
    row["floor"], row["split"] = floor(plant, make_law, ref, res, T, rounds=max(5, rounds))
    row["law_us"] = law_cost_us(make_law, ref, res, T)
    row["substeps"], row["samples"] = res.meta["substeps"], len(res.t)
    return row


# ----------------------------------------------------------------------------- set-up (step sizing)
def setup_rows(rounds: int) -> list[dict]:
    """Step sizing over the 16 mode points [ms]: all eigenvalues at every point with one BLAS thread (the
    sizing before the bound), the same with the BLAS's own threads (before single-threaded BLAS), and the
    bound (what ClosedLoop does now); medians and maxima of ``rounds`` calls each, interleaved."""
    from flexarm.sim import sizing
    from flexarm.sim.loop import fastest_mode, mode_points

    panda, q0 = flexible_panda()
    scara = thesis.scara2()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDF damping notice
        ur5 = with_drives(fa.load("ur5"))
    chain = serial_chain(28)
    arms = [("scara2", scara, cartesian_square(profile="literal")),
            ("panda", panda, rest_to_rest(q0, q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6]), 2.0, order=7)),
            ("ur5 drives", ur5, rest_to_rest(ur5.arm.neutral(), ur5.arm.neutral() + 0.3, 1.0)),
            ("chain28", chain, rest_to_rest(chain.arm.neutral(), chain.arm.neutral() + 0.1, 1.0))]
    rows = []
    for name, plant, ref in arms:
        qs = mode_points(ref)
        times: dict[str, list[float]] = {"exact1": [], "exactN": [], "bound": []}
        for _ in range(rounds):
            start = time.perf_counter()
            old = fastest_mode(plant, configurations=qs)
            times["exact1"].append(time.perf_counter() - start)
            start = time.perf_counter()
            stack = sizing.linearised_stack(plant, qs)
            sizing.exact_magnitudes(*stack)  # no thread limit
            times["exactN"].append(time.perf_counter() - start)
            start = time.perf_counter()
            new = fastest_mode(plant, configurations=qs, sample_time=T)
            times["bound"].append(time.perf_counter() - start)
        _, computed = sizing.sizing_magnitude(*sizing.linearised_stack(plant, qs), T)
        rows.append({"name": name, "n": plant.n, "computed": computed, "same": new == old,
                     "substeps": int(sizing.substeps_for(T, new)), "old_substeps": int(sizing.substeps_for(T, old)),
                     **{k: (float(np.median(v)), float(np.max(v))) for k, v in times.items()}})
    return rows


def print_setup(rows: list[dict], rounds: int) -> None:
    print(f"\nstep sizing (16 mode points, T = {1e3 * T:g} ms), median / max of {rounds} calls [ms]; "
          "'all eig.': every eigenvalue at every point")
    head = (f"{'arm':12s} {'n':>3s} {'all eig. 1 BLAS thread':>22s} {'all eig. BLAS threads':>22s} "
            f"{'bound':>15s} {'points computed':>15s} {'substeps old/new':>16s} {'|λ| same bits':>13s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        cell = lambda k, r=r: f"{1e3 * r[k][0]:.2f} / {1e3 * r[k][1]:.2f}"  # noqa: E731
        counts = f"{r['old_substeps']}/{r['substeps']}"
        print(f"{r['name']:12s} {r['n']:3d} {cell('exact1'):>22s} {cell('exactN'):>22s} {cell('bound'):>15s} "
              f"{r['computed']:>15d} {counts:>16s} {r['same']!s:>13s}")


def rtf_cell(r: dict, path: str) -> str:
    """'median [min-max]' of a path's real-time factor, or '-'."""
    v = r.get(f"rtf_{path}")
    return f"{v[0]:.1f} [{v[1]:.1f}-{v[2]:.1f}]" if v else "-"


def print_cases(rows: list[dict], rounds: int) -> None:
    print(f"simulate, ideal sensors, median [min-max] of {rounds} interleaved rounds per path; T control period, "
          "m RK4 steps per sample; RTF = simulated s / wall s\n")
    head = (f"{'case':16s} {'T [ms]':>6s} {'m':>2s} {'RTF py':>19s} {'RTF compiled':>19s} {'RTF mujoco-py':>19s} "
            f"{'RTF mujoco native':>19s} {'comp./native':>12s} {'RTF floor':>9s} {'wall/floor':>10s} {'law µs':>7s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        sim_t = float(r["native"].t[-1])
        vs = r.get("vs_anchor")
        print(f"{r['name']:16s} {1e3 * r['T']:6.2f} {r['substeps']:2d} {rtf_cell(r, 'py'):>19s} "
              f"{rtf_cell(r, 'native'):>19s} {rtf_cell(r, 'mujoco'):>19s} {rtf_cell(r, 'anchor'):>19s} "
              f"{f'{vs[0]:.2f}' if vs else '-':>12s} {sim_t / r['floor']:9.1f} "
              f"{r['wall_native'][0] / r['floor']:10.2f} {r['law_us']:7.1f}")
    print(f"\nagreement: |Δx| py-compiled (same bits: 0); MuJoCo from Python open loop and closed loop (same plant: "
          f"< 1e-6); |Δq1| native MuJoCo anchor - flexarm [rad] (tolerance {ANCHOR_TOLERANCE:.1e} at 1 ms: the "
          f"actuator PD is continuous, flexarm's law sampled; the ratio of the deviation at T and T/2 ~ 2 says "
          f"it is the sampling)")
    head = (f"{'case':16s} {'|Δx| py-comp':>12s} {'|Δx| mj open':>12s} {'|Δx| mj loop':>12s} {'|Δq1| anchor':>12s} "
            f"{'dev T/(T/2)':>11s} {'within':>6s} {'anchor ff tab. ms':>17s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        dev = r.get("dev_anchor")
        print(f"{r['name']:16s} {r['same']:12.1e} {r.get('dx_open', float('nan')):12.1e} "
              f"{r.get('dx_closed', float('nan')):12.1e} {dev if dev is not None else float('nan'):12.1e} "
              f"{r.get('dev_ratio', float('nan')):11.2f} {'-' if dev is None else str(dev <= ANCHOR_TOLERANCE):>6s} "
              f"{r.get('ff_ms', float('nan')):17.1f}")
    print("\nPinocchio floor split (calls x per-call cost):")
    for r in rows:
        parts = sorted(r["split"].items(), key=lambda kv: -kv[1][1])
        print(f"  {r['name']:16s} " + ", ".join(f"{k} {c} x -> {1e3 * s:.2f} ms" for k, (c, s) in parts[:6]))


def goal2(rows: list[dict]) -> list[tuple[str, bool]]:
    """Goal 2 with 10 % slack: compiled flexarm's RTF >= 0.9 x native MuJoCo's on each PD + gravity case
    (median of the per-round ratios), the anchor within its tolerance."""
    out = []
    for r in rows:
        if "vs_anchor" not in r:
            continue
        ratio = r["vs_anchor"][0]
        out.append((f"{r['name']}: compiled/native MuJoCo {ratio:.2f}", ratio >= 0.9))
        out.append((f"{r['name']}: |Δq1| anchor {r['dev_anchor']:.1e} <= {ANCHOR_TOLERANCE:.1e}",
                    r["dev_anchor"] <= ANCHOR_TOLERANCE))
    return out


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="interleaved timed rounds per case and path")
    parser.add_argument("--quick", action="store_true",
                        help="PD + gravity cases only; no set-up, lockstep-batch and law tables")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 unless goals 1-3 of the performance issue hold with 10 %% slack: every law "
                             "<= 1.1 x its goal (bench_laws), compiled RTF >= 0.9 x native MuJoCo's on PD + "
                             "gravity (scara2, panda), 64 panda rollouts batched on 2 threads >= 0.9 x native "
                             "mujoco.rollout on 2 threads and >= 0.9 x sequential, idle and with one core loaded, and "
                             "a Python law's lockstep batch >= 0.9 x sequential, idle and loaded")
    args = parser.parse_args(argv)
    try:
        import mujoco  # noqa: F401
        with_mujoco = True
    except ImportError:
        with_mujoco = False
        print("mujoco is not installed (pip install -e '.[bench]'): MuJoCo columns left empty\n")
        if args.check:
            sys.exit("check: goals 2 and 3 need mujoco")
    # warm-up: builds/loads the compiled step (once per machine) outside the timings
    scara = thesis.scara2()
    simulate(scara, PDGravity(scara, kp=100.0, kv=2.0), cartesian_square(profile="literal"), duration=0.01,
             sample_time=T)
    rows = [run_case(*case, rounds=args.rounds, with_mujoco=with_mujoco) for case in cases(args.quick)]
    print_cases(rows, args.rounds)
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_batch
    import bench_laws

    if not args.quick:
        setup = setup_rows(max(3, args.rounds))
        print_setup(setup, max(3, args.rounds))
        print()
        batch = bench_batch.main(["--rounds", str(max(2, args.rounds // 2)), "--no-goal3"])  # lockstep, 1-2 threads
    verdicts = [] if args.quick else list(batch["verdicts"])
    if with_mujoco and (args.check or not args.quick):
        g3 = bench_batch.goal3(64, max(3, args.rounds // 2))
        bench_batch.print_goal3(g3)
        verdicts += g3["verdicts"] + [(f"goal 3 anchor |Δq1| {g3['dev']:.1e} <= {g3['tolerance']:.1e}",
                                       g3["dev"] <= g3["tolerance"])]
    if args.check or not args.quick:
        print()
        try:
            # (each round replays every law once, ~1 s: at least bench_laws' own 11 rounds)
            bench_laws.main(["--rounds", str(max(11, args.rounds)), *(["--check"] if args.check else [])])
            laws_ok = True
        except SystemExit as exc:  # bench_laws --check: 1 when a law is above its goal (listed above)
            laws_ok = exc.code in (0, None)
        verdicts.append(("goal 1: every law within its goal + 10 % (bench_laws)", laws_ok))
    if args.check:
        verdicts = [(text, ok) for text, ok in goal2(rows)] + verdicts
        print("\ncheck (goals 1-3, 10 % slack, one run):")
        for text, ok in verdicts:
            print(f"  {'ok   ' if ok else 'FAIL '} {text}")
        if not all(ok for _, ok in verdicts):
            sys.exit(1)
    return rows


if __name__ == "__main__":
    main()
