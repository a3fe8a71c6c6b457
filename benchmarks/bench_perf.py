"""flexarm ``simulate`` against its own Pinocchio-call floor and against the same plant stepped by MuJoCo.

Run: ``python benchmarks/bench_perf.py [--rounds R] [--quick] [--check]`` (MuJoCo: ``pip install -e ".[bench]"``;
without it the MuJoCo columns are left empty).

Cases (ideal sensors, one rollout each, best of R; RK4 at the step ``simulate`` picks, 1 kHz control):
  * PD + gravity compensation (``PDGravity``) on scara2 (Cartesian square of 5.7) and on the flexible
    panda (septic joint move of ``bench_sim``);
  * the chapter 5 motor-only sliding-observer law (``ch5.working_law``, ObserverTracking) on scara2;
  * the chapter 3 adaptive law (``AdaptiveController``, link + motor feedback) on the flexible panda.

Columns:
  * RTF py / RTF native: real-time factor (simulated s / wall s of the whole ``simulate`` call) with the
    Python plant step (``FLEXARM_NATIVE=0``) and with the compiled one (default);
  * RTF mujoco: the same plant modelled in MuJoCo (per joint two coincident hinges: rotor hinge with
    armature Jm and damping Dm, deflection hinge with stiffness Ks, link damping D through a fixed
    tendon over both), RK4 at the same step, stepped from Python with the same law (reference
    tabulated in the timing, the law gets the same Measurement/ReferenceSample objects, built the same
    way). Before timing, MuJoCo is driven open loop by flexarm's torque sequence from the same initial
    state and its state must match flexarm's to 1e-6 (the ``|Δx|`` column);
  * floor: the Pinocchio-call floor of the flexarm run: every Pinocchio call the run makes (counted by
    wrapping the ``pinocchio`` functions for one run; the compiled step's ABA and end-point kinematics
    counted by formula: samples x substeps x 4 ABA; one FK per sample for the end point, one more
    when the reference has no desired end point of its own) x its per-call cost measured here
    with timeit on the arguments of the run (best of R);
  * law µs: per-sample cost of the law (replayed on the run's own measurements, mean of one pass).

What the flexarm wall time holds and MuJoCo's does not: tabulating the reference is in both; sizing the
RK4 step from the plant's modes, the end-point kinematics of the Result and the logging of the law's
internals are flexarm's only (the MuJoCo model is built before its timing starts).

Then (not with ``--quick``) the batched-rollout table of ``bench_batch.py``: 64 rollouts in lockstep
against 64 sequential runs.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import os
import sys
import time
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

import flexarm.scenarios.ch3 as ch3
import flexarm.scenarios.ch5 as c5
from flexarm.control import PDGravity
from flexarm.flexjoint import thesis
from flexarm.scenarios.baselines import flexible_panda
from flexarm.signals import ReferenceSample
from flexarm.sim import simulate
from flexarm.sim.loop import measurement
from flexarm.sim.result import REF_KEYS
from flexarm.trajectories import cartesian_square, rest_to_rest

T = 0.001
#: added to a link's rotational inertia about its centre of mass when that is singular (scara2's point
#: masses): MuJoCo requires a positive definite inertia; the effect on the response is ~1e-10 relative.
INERTIA_EPS = 1e-10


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
def mujoco_xml(plant, timestep: float) -> str:
    """MJCF of the flexible-joint plant: per joint a rotor hinge (armature Jm, damping Dm, motor) and a
    coincident deflection hinge (stiffness Ks) in the link body; link damping D by a fixed tendon."""
    model = plant.arm.model
    axes = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(model.parents[j], []).append(j)

    def f(a) -> str:
        return " ".join(repr(float(x)) for x in np.ravel(a))

    def body(j: int, indent: str) -> str:
        joint, M, inertia = model.joints[j], model.jointPlacements[j], model.inertias[j]
        short = joint.shortname()
        axis = axes.get(short) or tuple(joint.extract().axis)
        i = joint.idx_v
        quat = pin.Quaternion(M.rotation).coeffs()  # x y z w
        I = np.array(inertia.inertia)
        if np.linalg.eigvalsh(I).min() < INERTIA_EPS:  # point masses (scara2): MuJoCo needs I > 0
            I = I + INERTIA_EPS * np.eye(3)
        out = [f'{indent}<body name="link{i}" pos="{f(M.translation)}" quat="{f([quat[3], *quat[:3]])}">',
               f'{indent}  <inertial pos="{f(inertia.lever)}" mass="{float(inertia.mass)!r}" '
               f'fullinertia="{f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>',
               f'{indent}  <joint name="rotor{i}" type="hinge" axis="{f(axis)}" armature="{float(plant.Jm[i])!r}" '
               f'damping="{float(plant.Dm[i])!r}"/>',
               f'{indent}  <joint name="defl{i}" type="hinge" axis="{f(axis)}" stiffness="{float(plant.Ks[i])!r}"/>']
        out += [body(c, indent + "  ") for c in children.get(j, [])]
        out.append(f"{indent}</body>")
        return "\n".join(out)

    n = plant.n
    tendons = "\n".join(f'    <fixed name="d{i}" damping="{float(plant.D[i])!r}"><joint joint="rotor{i}" coef="1"/>'
                        f'<joint joint="defl{i}" coef="1"/></fixed>' for i in range(n))
    motors = "\n".join(f'    <motor joint="rotor{i}" gear="1"/>' for i in range(n))
    return f"""<mujoco model="flexarm twin">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="RK4" gravity="{f(model.gravity.linear)}">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
{chr(10).join(body(c, "    ") for c in children.get(0, []))}
  </worldbody>
  <tendon>
{tendons}
  </tendon>
  <actuator>
{motors}
  </actuator>
</mujoco>"""


class MujocoTwin:
    def __init__(self, plant, T: float, substeps: int):
        import mujoco
        self.mj, self.n, self.substeps, self.T = mujoco, plant.n, substeps, T
        self.model = mujoco.MjModel.from_xml_string(mujoco_xml(plant, T / substeps))
        self.data = mujoco.MjData(self.model)
        assert self.model.nq == 2 * plant.n and self.model.nu == plant.n

    def set_state(self, x) -> None:
        n, d = self.n, self.data
        q1, v1, q2, v2 = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
        self.mj.mj_resetData(self.model, d)
        d.qpos[0::2], d.qpos[1::2] = q2, q1 - q2
        d.qvel[0::2], d.qvel[1::2] = v2, v1 - v2

    def state(self) -> np.ndarray:
        d = self.data
        q2, v2 = d.qpos[0::2], d.qvel[0::2]
        return np.concatenate([q2 + d.qpos[1::2], v2 + d.qvel[1::2], q2, v2])

    def open_loop(self, x0, U) -> np.ndarray:
        self.set_state(x0)
        X = [self.state()]
        for u in U[:-1]:
            self.data.ctrl[:] = u
            for _ in range(self.substeps):
                self.mj.mj_step(self.model, self.data)
            X.append(self.state())
        return np.array(X)

    def closed_loop(self, law, ref, x0, N: int) -> tuple[float, np.ndarray]:
        """Wall time of N samples with ``law`` in the loop (ideal sensors, a2 by (5.7)); the states."""
        mj, model, d, n, m, T = self.mj, self.model, self.data, self.n, self.substeps, self.T
        start = time.perf_counter()  # the reference is tabulated inside the timing, as simulate does
        t = np.arange(N) * T
        R = ref.sample(t)
        ee = R.get("x")
        rows = zip(t.tolist(), *(R[key] for key in REF_KEYS), itertools.repeat(None) if ee is None else ee,
                   strict=False)
        keys = tuple(sorted(law.measures))
        name = type(law).__name__
        self.set_state(x0)
        Q, V = np.empty((N, 2 * n)), np.empty((N, 2 * n))
        qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
        step, new_sample = mj.mj_step, tuple.__new__
        for k, row in enumerate(rows):
            Q[k], V[k] = qpos, qvel
            q2, v2 = Q[k, 0::2], V[k, 0::2]
            y = {"q2": q2, "v2": v2}
            if "q1" in keys:
                y["q1"] = q2 + Q[k, 1::2]
            if "v1" in keys:
                y["v1"] = v2 + V[k, 1::2]
            if "a2" in keys:
                y["a2"] = np.zeros(n) if k == 0 else (v2 - V[k - 1, 0::2]) / T
            tk = k * T
            meas = measurement(tk, {s: y[s] for s in keys}, name)  # what simulate hands the law
            r = new_sample(ReferenceSample, row)  # built as simulate builds it
            if k == 0:
                law.reset(tk, meas, r)
            ctrl[:] = law(tk, meas, r)
            if k < N - 1:
                for _ in range(m):
                    step(model, d)
        wall = time.perf_counter() - start
        X = np.hstack([Q[:, 0::2] + Q[:, 1::2], V[:, 0::2] + V[:, 1::2], Q[:, 0::2], V[:, 0::2]])
        return wall, X


# ----------------------------------------------------------------------------- one case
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


def run_case(name, plant, make_law, ref, T: float, rounds: int, with_mujoco: bool) -> dict:
    """One case: the rounds of the three paths interleaved (py, native, MuJoCo, py, native, ...), so that a
    slow spell of the machine hits all of them; the best of each is kept."""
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
    twin = None
    if with_mujoco:
        twin = MujocoTwin(plant, T, res.meta["substeps"])
        X_open = twin.open_loop(res.x[0], res.u)
        row["dx_open"] = float(np.abs(X_open - res.x).max())
        assert row["dx_open"] < 1e-6, f"{name}: MuJoCo twin differs from flexarm by {row['dx_open']:.3g}"
    walls: dict[str, list[float]] = {"py": [], "native": [], "mujoco": []}
    for _ in range(rounds):
        walls["py"].append(timed_simulate(False)[0])
        walls["native"].append(timed_simulate(True)[0])
        if twin is not None:
            wall, X_mj = twin.closed_loop(make_law(), ref, res.x[0], len(res.t))
            walls["mujoco"].append(wall)
            row["dx_closed"] = float(np.abs(X_mj - res.x).max())
    sim_t = float(res.t[-1])
    row["wall_py"], row["wall_native"] = min(walls["py"]), min(walls["native"])
    row["rtf_py"], row["rtf_native"] = sim_t / row["wall_py"], sim_t / row["wall_native"]
    if twin is not None:
        row["rtf_mujoco"] = sim_t / min(walls["mujoco"])
    row["same"] = float(np.abs(row["py"].x - res.x).max())
    row["floor"], row["split"] = floor(plant, make_law, ref, res, T, rounds=max(5, rounds))
    row["law_us"] = law_cost_us(make_law, ref, res, T)
    row["substeps"], row["samples"] = res.meta["substeps"], len(res.t)
    return row


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="timed runs per case and path (best is kept)")
    parser.add_argument("--quick", action="store_true", help="PD + gravity cases only, no batch table")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 unless, for PD + gravity, compiled/MuJoCo >= 0.9 and wall/floor <= 2.75 "
                             "(the targets 1.0 and 2.5 with a 10 %% margin for a noisy machine)")
    args = parser.parse_args(argv)
    try:
        import mujoco  # noqa: F401
        with_mujoco = True
    except ImportError:
        with_mujoco = False
        print("mujoco is not installed (pip install -e '.[bench]'): MuJoCo columns left empty\n")
    # warm-up: builds/loads the compiled step (once per machine) outside the timings
    scara = thesis.scara2()
    simulate(scara, PDGravity(scara, kp=100.0, kv=2.0), cartesian_square(profile="literal"), duration=0.01,
             sample_time=T)
    rows = [run_case(*case, rounds=args.rounds, with_mujoco=with_mujoco) for case in cases(args.quick)]
    print(f"simulate, ideal sensors, best of {args.rounds} runs per path; T control period, m RK4 steps per sample\n")
    head = (f"{'case':16s} {'T [ms]':>6s} {'m':>2s} {'RTF py':>7s} {'RTF native':>10s} {'RTF mujoco':>10s} "
            f"{'RTF floor':>9s} "
            f"{'native/mj':>9s} {'native/py':>9s} {'wall/floor':>10s} {'law µs':>7s} {'|Δx| py-nat':>11s} "
            f"{'|Δx| mj open':>12s} {'|Δx| mj loop':>12s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        sim_t = float(r["native"].t[-1])
        mj = r.get("rtf_mujoco")
        print(f"{r['name']:16s} {1e3 * r['T']:6.2f} {r['substeps']:2d} {r['rtf_py']:7.1f} {r['rtf_native']:10.1f} "
              f"{mj if mj else float('nan'):10.1f} {sim_t / r['floor']:9.1f} "
              f"{r['rtf_native'] / mj if mj else float('nan'):9.2f} {r['rtf_native'] / r['rtf_py']:9.2f} "
              f"{r['wall_native'] / r['floor']:10.2f} {r['law_us']:7.1f} {r['same']:11.1e} "
              f"{r.get('dx_open', float('nan')):12.1e} {r.get('dx_closed', float('nan')):12.1e}")
    print("\nPinocchio floor split (calls x per-call cost):")
    for r in rows:
        parts = sorted(r["split"].items(), key=lambda kv: -kv[1][1])
        print(f"  {r['name']:16s} " + ", ".join(f"{k} {c} x -> {1e3 * s:.2f} ms" for k, (c, s) in parts[:6]))
    if args.check:
        bad = [f"{r['name']}: compiled/MuJoCo {r['rtf_native'] / r['rtf_mujoco']:.2f} < 0.9"
               for r in rows if "PD+g" in r["name"] and r.get("rtf_mujoco") and r["rtf_native"] / r["rtf_mujoco"] < 0.9]
        bad += [f"{r['name']}: wall/floor {r['wall_native'] / r['floor']:.2f} > 2.75"
                for r in rows if "PD+g" in r["name"] and r["wall_native"] / r["floor"] > 2.75]
        print("\ncheck: " + ("; ".join(bad) if bad else "PD + gravity within the margins"))
        if bad:
            sys.exit(1)
    if not args.quick:  # batched rollouts: 64 in lockstep against 64 sequential runs
        print()
        sys.path.insert(0, str(Path(__file__).parent))
        import bench_batch
        bench_batch.main(["--rounds", str(max(2, args.rounds // 2))])
    return rows


if __name__ == "__main__":
    main()
