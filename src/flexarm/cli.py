"""The ``flexarm`` command.

    flexarm run [SCENARIO ...]   run scenarios (default: the thesis SCARA square with the baselines),
                                 print a metrics table, write plots + the saved Result to runs/<name>/
    flexarm run --robot panda --controller pd_gravity --trajectory move
    flexarm scenarios | robots | controllers
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

DEFAULT_RUN = ("ch5.square_pd", "ch5.r2_exact", "ch5.square_computed_torque")


def _positive_seconds(text: str) -> float:
    """argparse type: a finite time > 0 [s] (0 would otherwise read as "not given")."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite time > 0 [s], got {text}")
    return value


def _json(obj) -> str:
    """Strict JSON: a non-finite number (a diverged run's last torque can be NaN) is written as null."""

    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple, np.ndarray)):
            return [clean(v) for v in x]
        if isinstance(x, (float, np.floating)):
            return float(x) if np.isfinite(x) else None
        return x

    return json.dumps(clean(obj), indent=2, allow_nan=False)


def _table(rows: list[tuple[str, dict]]) -> str:
    head = f"{'scenario':32s} {'status':9s} {'max e [deg]':>20s} {'rms e [deg]':>20s} {'max cart [m]':>12s} " \
           f"{'max |u| [Nm]':>20s}"
    lines = [head, "-" * len(head)]
    fmt = lambda v: "/".join(f"{x:.3g}" for x in v)  # noqa: E731
    for name, m in rows:
        cart = m.get("max_cartesian_error_m", float("nan"))
        lines.append(f"{name:32s} {m['status']:9s} {fmt(m['max_link_error_deg']):>20s} "
                     f"{fmt(m['rms_link_error_deg']):>20s} {cart:12.3e} {fmt(m['max_abs_u']):>20s}")
    return "\n".join(lines)


def _custom(args):
    from flexarm import control, scenarios, trajectories
    from flexarm.flexjoint import thesis
    from flexarm.scenarios.baselines import flexible_panda

    if args.robot in ("scara2", "one_link"):
        plant = getattr(thesis, args.robot)()
        q0 = np.zeros(plant.n) + (0.3 if args.robot == "one_link" else 0.0)
    elif args.robot == "panda":
        plant, q0 = flexible_panda()
    else:
        from flexarm import FlexibleJointArm, load
        from flexarm.flexjoint import stiffness_for_frequency

        arm = load(args.robot)
        q0 = arm.neutral()
        plant = FlexibleJointArm(arm, stiffness=stiffness_for_frequency(arm, 60.0, 0.5, q1=q0), rotor_inertia=0.5,
                                 motor_damping=1.0, gear_ratio=100.0)
    if args.trajectory in ("square", "square_smooth"):
        if plant.n != 2:
            raise SystemExit("the square trajectory is defined for the 2-link SCARA only")
        ref = trajectories.cartesian_square(profile="literal" if args.trajectory == "square" else "smooth")
    else:
        ref = trajectories.rest_to_rest(q0, q0 + 0.4, 1.5, order=7)
    ctl_cls = control.CATALOG[args.controller][0]
    wn = 30.0
    kwargs = {"pd": {}, "pd_gravity": {"kp": 400.0 * plant.rotor_inertia, "kv": 60.0 * plant.rotor_inertia},
              "computed_torque": {"kp": wn**2, "kv": 2 * wn}}[args.controller]
    ctl = ctl_cls(plant, **kwargs)
    name = f"{args.robot}_{args.controller}_{args.trajectory}"
    return scenarios.Scenario(name, plant, ctl, ref, {"sample_time": args.sample_time or 0.002})


def cmd_run(args) -> int:
    from flexarm import scenarios
    from flexarm.errors import DivergenceError
    from flexarm.sim import LowPass, Sensors

    if args.robot or args.controller or args.trajectory:
        args.robot = args.robot or "scara2"
        args.controller = args.controller or "pd"
        args.trajectory = args.trajectory or ("square" if args.robot == "scara2" else "move")
        todo = [_custom(args)]
    else:
        todo = [scenarios.get(name) for name in (args.scenario or DEFAULT_RUN)]
    rows, out_root = [], Path(args.out)
    for sc in todo:
        overrides = {"progress": not args.json}
        if args.sample_time:
            overrides["sample_time"] = args.sample_time
        if args.duration:
            overrides["duration"] = args.duration
        if args.noise:
            overrides["sensors"] = Sensors(noise={"v2": args.noise}, filters={"v2": LowPass()} if args.filter else {})
        try:
            res = sc.run(**overrides)
        except DivergenceError as exc:
            print(f"{sc.name}: {exc}", file=sys.stderr)
            res = exc.result
        m = res.metrics()
        rows.append((sc.name, m))
        folder = out_root / sc.name.replace("/", "_")
        folder.mkdir(parents=True, exist_ok=True)
        res.save(folder / "result.npz")
        (folder / "metrics.json").write_text(_json(m))
        if not args.no_plots:
            import matplotlib.pyplot as plt

            fig = res.plot(folder / "plots.png")
            plt.close(fig)
        if not args.no_html:
            from flexarm.errors import FlexarmError
            from flexarm.viz import save_html

            try:
                save_html(res, folder / "run.html", plant=sc.plant)
            except FlexarmError as exc:
                print(f"{sc.name}: no Meshcat HTML ({exc})", file=sys.stderr)
    if args.json:
        print(_json({name: m for name, m in rows}))
    else:
        print(_table(rows))
        print(f"\nresults, metrics and plots written to {out_root}/<scenario>/")
    return 0 if all(m["status"] == "ok" for _, m in rows) else 1


def cmd_sweep(args) -> int:
    import matplotlib.pyplot as plt

    from flexarm.scenarios.studies import LAWS, square_mismatch
    from flexarm.sweep import save_table, sweep, uniform_samples
    from flexarm.viz import sweep_figure

    laws = args.law.split(",")
    unknown = [law for law in laws if law not in LAWS]
    if unknown:
        raise SystemExit(f"unknown law(s) {unknown}; sweepable laws: {', '.join(LAWS)}")
    samples = []
    for law in laws:
        extra = {"law": law, "spread": args.spread, **({"duration": args.duration} if args.duration else {}),
                 **({"box": "table_6_1"} if args.table_6_1 else {})}
        samples += uniform_samples(args.samples, {}, seed=args.seed, **extra)
    table = sweep(square_mismatch, samples, n_workers=args.workers, progress=not args.json)
    out = Path(args.out)
    save_table(table, out / "table.csv")
    fig = sweep_figure(table, metric="max_cartesian_error_m")
    fig.savefig(out / "sweep.png", dpi=110)
    plt.close(fig)
    summary = {}
    for law in laws:
        sub = table[table["p.law"] == law]
        ok = sub[sub["status"] == "ok"]
        cart = ok["max_cartesian_error_m"] if len(ok) else []
        summary[law] = {"runs": len(sub), "ok": len(ok), "success_rate": len(ok) / max(len(sub), 1),
                        "median_max_cartesian_error_m": float(np.median(cart)) if len(ok) else None,
                        "p95_max_cartesian_error_m": float(np.percentile(cart, 95)) if len(ok) else None}
    (out / "summary.json").write_text(_json(summary))
    print(_json(summary))
    if not args.json:
        print(f"table, summary and plot written to {out}/")
    return 0


def cmd_scenarios(args) -> int:
    from flexarm import scenarios

    for name, summary in scenarios.names().items():
        print(f"{name:32s} {summary}")
    return 0


def cmd_robots(args) -> int:
    from flexarm.urdf import robots

    print(f"{'robot':28s} {'DOF':>4s} {'nq':>4s} {'cont.':>5s}  {'source':18s} note")
    for r in robots():
        dof = "-" if r["dof"] is None else str(r["dof"])
        nq = "-" if r["nq"] is None else str(r["nq"])
        cont = "-" if r["continuous"] is None else str(r["continuous"])
        print(f"{r['name']:28s} {dof:>4s} {nq:>4s} {cont:>5s}  {r['source']:18s} {r['note']}")
    return 0


def cmd_controllers(args) -> int:
    from flexarm.control import CATALOG

    for name, (cls, line) in CATALOG.items():
        print(f"{name:18s} {cls.__name__:22s} {line}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flexarm", description="Motion control of robot arms with flexible joints.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run scenarios and write metrics, plots and results")
    r.add_argument("scenario", nargs="*",
                   help="scenario names (default: the SCARA square, PD vs sliding-observer tracking)")
    r.add_argument("--robot", help="custom run: robot name (scara2, one_link, panda, ur5, ...)")
    r.add_argument("--controller", help="custom run: law (see `flexarm controllers`)")
    r.add_argument("--trajectory", choices=("square", "square_smooth", "move"), help="custom run: reference")
    r.add_argument("--duration", type=_positive_seconds, help="simulated time [s]")
    r.add_argument("--sample-time", type=_positive_seconds, help="control period [s]")
    r.add_argument("--noise", type=float, help="white noise std on the motor velocity q̇2 [rad/s]")
    r.add_argument("--filter", action="store_true", help="3rd-order Butterworth at 0.3 Nyquist on q̇2 (5.7)")
    r.add_argument("--out", default="runs", help="output folder (default: runs/)")
    r.add_argument("--json", action="store_true", help="print the metrics as JSON")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    r.add_argument("--no-html", action="store_true", help="skip the Meshcat HTML")
    r.set_defaults(func=cmd_run)
    w = sub.add_parser("sweep", help="Monte Carlo over mismatched models on the SCARA square (Dask)")
    w.add_argument("--law", default="pd,computed_torque,robust,tracking,adaptive",
                   help="comma-separated laws to compare (see flexarm.scenarios.studies)")
    w.add_argument("--samples", type=int, default=200, help="models drawn per law")
    w.add_argument("--spread", type=float, default=0.5, help="relative spread of every model parameter (0.5 = ±50%%)")
    w.add_argument("--table-6-1", action="store_true", help="draw models inside Table 6.1's bounds instead")
    w.add_argument("--seed", type=int, default=1)
    w.add_argument("--workers", type=int, default=None, help="local worker processes (default: cores)")
    w.add_argument("--duration", type=float, help="simulated time per run [s]")
    w.add_argument("--out", default="runs/sweep")
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=cmd_sweep)
    for name, fn, text in (("scenarios", cmd_scenarios, "list the scenarios"),
                           ("robots", cmd_robots, "list the named robots with their DOF"),
                           ("controllers", cmd_controllers, "list the control laws")):
        sub.add_parser(name, help=text).set_defaults(func=fn)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
