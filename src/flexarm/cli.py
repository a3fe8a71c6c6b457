"""The ``flexarm`` command.

    flexarm run [SCENARIO ...]   run scenarios (default: the thesis SCARA square with the baselines),
                                 print a metrics table, write plots + the saved Result to runs/<name>/
    flexarm run --robot SOURCE --controller LAW [--reference move|line] [--json]
                                 any URDF file or named robot, any registered law (see `flexarm run --help`)
    flexarm sweep [--law pd,robust ...]   Monte Carlo over mismatched models on the SCARA square
    flexarm scenarios | robots | controllers

Errors print one line ``flexarm: error: ...`` and exit 2 (``--debug``: the traceback); a diverged run
exits 1, Ctrl-C 130 (what finished is kept; every file is written atomically, a run's files as a set).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import sys
import warnings
from pathlib import Path

import numpy as np

from flexarm.errors import ConfigError, FlexarmError

DEFAULT_RUN = ("ch5.square_pd", "ch5.r2_exact", "ch5.square_computed_torque")


def positive_seconds(text: str) -> float:
    """argparse type: a finite time > 0 [s] (0 would otherwise read as "not given")."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite time > 0 [s], got {text}")
    return value


def to_json(obj) -> str:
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


# ---------------------------------------------------------------------------- custom runs: plant, reference, law
#: Robots that keep the thesis tables (Tables 2.1, 2.2) instead of drives derived from the URDF.
THESIS_ROBOTS = ("scara2", "one_link")
#: Default control period of a custom run [s] (the thesis's 2 ms).
DEFAULT_SAMPLE_TIME = 0.002
#: Default duration of a custom move or line [s].
DEFAULT_MOVE_DURATION = 1.5
#: Default joint amplitude of ``--reference move`` [rad]: min(0.4, a quarter of each joint's range).
DEFAULT_MOVE_AMPLITUDE = 0.4
#: Default length of ``--reference line``, as a fraction of the end effector's distance from the first joint.
DEFAULT_LINE_FRACTION = 0.1
#: Most samples one run may have (duration / sample time); beyond, the run is refused before it starts.
MAX_RUN_SAMPLES = 10_000_000
#: Until every law has a default construction (``cls.default``, ``flexarm.analysis.checked_law``), these
#: laws are built with the settings the CLI always used: (model) -> keyword arguments.
_LEGACY_KWARGS = {
    "pd": lambda model: {},
    "pd_gravity": lambda model: {"kp": 400.0 * model.rotor_inertia, "kv": 60.0 * model.rotor_inertia},
    "computed_torque": lambda model: {"kp": 30.0**2, "kv": 2 * 30.0},
}


def folder_name(text: str) -> str:
    """A readable output-folder name for any robot source, scenario or law name: the file stem of a path
    (``../robots/arm.urdf`` -> ``arm``), ``urdf`` for an XML string, characters outside
    ``[A-Za-z0-9_.+-]`` replaced by ``_``, never starting with a dot (no hidden folders)."""
    text = str(text).strip()
    if text.startswith("<"):
        text = "urdf"
    elif text.lower().endswith((".urdf", ".xml")) or "/" in text or "\\" in text:
        text = Path(text.replace("\\", "/")).stem or Path(text).name
    text = re.sub(r"[^A-Za-z0-9_.+-]+", "_", text).lstrip("._")
    return text or "robot"


def info(args, text: str) -> None:
    """Set-up reports (drive table, pre-run check): on stdout, or on stderr when stdout is JSON."""
    if text:
        print(text, file=sys.stderr if args.json else sys.stdout)


def robot_plant(args):
    """The plant of a custom run and its start pose q0 (n,) [rad]."""
    from flexarm.flexjoint import thesis

    if args.robot in THESIS_ROBOTS:
        plant = getattr(thesis, args.robot)()
        q0 = np.zeros(plant.n) + (0.3 if args.robot == "one_link" else 0.0)
        for flag, value in (("--package-dir", args.package_dir), ("--lock", args.lock), ("--ee-frame", args.ee_frame),
                            ("--frequency", args.frequency)):
            if value:
                raise ConfigError(f"{flag} does not apply to {args.robot!r}: the thesis robots keep their tables "
                                  "(Tables 2.1, 2.2)")
    else:
        from flexarm import load

        arm = load(args.robot, package_dirs=args.package_dir or None, locked_joints=args.lock,
                   ee_frame=args.ee_frame, check_meshes=not args.no_meshes)
        plant = drives(arm, args.frequency)
        q0 = start_pose(arm)
    if args.start is not None:
        q0 = _start_from_option(plant.arm, args.start)
    return plant, q0


def drives(arm, frequency: float | None):
    """The flexible-joint plant of a URDF arm: :func:`flexarm.flexjoint.with_drives` (``frequency`` [Hz] =
    lowest locked-rotor joint mode, None: from the drive data). The one place the CLI builds drives."""
    from flexarm import flexjoint

    if hasattr(flexjoint, "with_drives"):
        return flexjoint.with_drives(arm, frequency=frequency)
    # before with_drives exists: the construction the CLI always used (one rotor inertia for every joint)
    from flexarm import FlexibleJointArm

    omega = 60.0 if frequency is None else 2 * np.pi * frequency
    q0 = start_pose(arm)
    return FlexibleJointArm(arm, stiffness=flexjoint.stiffness_for_frequency(arm, omega, 0.5, q1=q0),
                            rotor_inertia=0.5, motor_damping=1.0, gear_ratio=100.0)


def start_pose(arm) -> np.ndarray:
    """Start pose of a custom run (n,) [rad or m]: Pinocchio's neutral, except the joints whose neutral lies
    outside their limits (e.g. the panda's elbow), which start at the middle of their range (said in a
    notice)."""
    q0 = np.array(arm.neutral(), dtype=float)
    lo, hi = arm.position_limits
    out = (q0 < lo) | (q0 > hi)
    if out.any():
        q0[out] = 0.5 * (lo[out] + hi[out])
        moved = ", ".join(f"{arm.joint_names[j]} = {q0[j]:.4g}" for j in np.flatnonzero(out))
        warnings.warn(f"start pose: neutral outside the joint limits, started at mid-range instead: {moved} "
                      "(give --start to choose)", stacklevel=2)
    return q0


def _start_from_option(arm, text: str) -> np.ndarray:
    try:
        q0 = np.array([float(v) for v in text.split(",")], dtype=float)
    except ValueError:
        raise ConfigError(f"--start must be {arm.n} comma-separated joint positions [rad or m], got {text!r}") from None
    if q0.shape != (arm.n,) or not np.all(np.isfinite(q0)):
        raise ConfigError(f"--start must be {arm.n} finite comma-separated joint positions, got {text!r}")
    lo, hi = arm.position_limits
    bad = np.flatnonzero((q0 < lo) | (q0 > hi))
    if bad.size:
        j = bad[0]
        raise ConfigError(f"--start: joint {arm.joint_names[j]!r} = {q0[j]:g} is outside its limits "
                          f"[{lo[j]:g}, {hi[j]:g}]")
    return q0


def reference(kind: str, plant, q0: np.ndarray, *, amplitude: float | None = None, duration: float | None = None):
    """The reference of a custom run, from the start pose ``q0``.

    ``move``: septic rest-to-rest joint move to q0 ± amplitude [rad] per joint (default
    min(0.4 rad, a quarter of the joint's range); −amplitude where +amplitude leaves the limits);
    ``line``: a straight end-effector line (:func:`flexarm.trajectories.cartesian_line`) of length
    ``amplitude`` [m] (default 0.1 × the end effector's distance from the first joint) along the
    direction the end effector moves most easily at q0 (the leading left singular vector of the position
    Jacobian); ``square``/``square_smooth``: the Cartesian square of 5.7 (2-link SCARA only).
    ``duration`` [s]: of the move or line (default 1.5 s).
    """
    from flexarm import trajectories

    arm = plant.arm
    if kind in ("square", "square_smooth"):
        if plant.n != 2:
            raise ConfigError(f"--reference {kind} is defined for the 2-link SCARA only ({arm.name!r} has n = "
                              f"{plant.n}); use move or line")
        return trajectories.cartesian_square(profile="literal" if kind == "square" else "smooth")
    duration = DEFAULT_MOVE_DURATION if duration is None else duration
    lo, hi = arm.position_limits
    if kind == "move":
        span = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
        amp = np.minimum(DEFAULT_MOVE_AMPLITUDE, 0.25 * span) if amplitude is None else np.full(plant.n, amplitude)
        q1 = np.where(q0 + amp <= hi, q0 + amp, q0 - amp)
        bad = np.flatnonzero((q1 < lo) | (q1 > hi))
        if bad.size:
            j = bad[0]
            raise ConfigError(f"--amplitude {amp[j]:g}: joint {arm.joint_names[j]!r} cannot move that far either way "
                              f"from {q0[j]:g} inside its limits [{lo[j]:g}, {hi[j]:g}]")
        return trajectories.rest_to_rest(q0, q1, duration, order=7)
    if kind == "line":
        p0 = arm.frame_position(q0)
        J = arm.frame_jacobian(q0)[:3]
        U = np.linalg.svd(J)[0]
        direction = U[:, 0] * np.sign(U[np.argmax(np.abs(U[:, 0])), 0])
        if amplitude is None:
            reach = np.linalg.norm(p0 - arm.frame_position(q0, arm.joint_names[0]))
            amplitude = DEFAULT_LINE_FRACTION * reach
            if not amplitude > 0:
                raise ConfigError(f"--reference line: the end effector of {arm.name!r} sits on its first joint at "
                                  "the start pose; give --amplitude [m] or --start")
        try:
            return trajectories.cartesian_line(arm, q0, p0 + amplitude * direction, duration)
        except ConfigError as exc:
            pose = ", ".join(f"{v:.4g}" for v in q0)
            raise ConfigError(f"--reference line from the start pose [{pose}]: {exc}; choose another --start "
                              "(or --amplitude)") from exc
    raise ConfigError(f"--reference must be move, line, square or square_smooth, got {kind!r}")


def law_names() -> list[str]:
    """Every registered law (:mod:`flexarm.control.registry`, user registrations included)."""
    from flexarm.control import registry

    return list(registry.names())


def _law_class(name: str):
    names = law_names()
    if name not in names:
        import difflib

        close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
        raise ConfigError(f"--controller {name!r} is not a registered law" + (f"; did you mean {close}?" if close
                                                                                else "")
                          + f" Laws: {', '.join(names)}")
    from flexarm.control import registry

    return registry.get(name).cls


def build_law(name: str, model, *, sample_time: float, reference):
    """The law ``name`` for ``model`` and its pre-run report (None when there is none).

    :func:`flexarm.analysis.checked_law` (default construction + sampled-data check, retuned or refused)
    when it exists; else the class's ``default`` construction; else, for ``pd``, ``pd_gravity`` and
    ``computed_torque``, the settings the CLI always used. The one place the CLI builds laws. The check
    sees ``model`` only, as a designer would: with ``--mismatch`` the truth may still diverge.
    """
    from flexarm import analysis

    cls = _law_class(name)
    if hasattr(analysis, "checked_law"):
        return analysis.checked_law(name, model, sample_time=sample_time, reference=reference)
    if hasattr(cls, "default"):
        return cls.default(model, sample_time=sample_time, reference=reference), None
    if name in _LEGACY_KWARGS:
        return cls(model, **_LEGACY_KWARGS[name](model)), None
    raise ConfigError(f"--controller {name!r}: {cls.__name__} has no default construction yet (no "
                      f"{cls.__name__}.default); build it in Python with explicit gains")


def _custom(args):
    from flexarm import scenarios

    args.robot = args.robot or "scara2"
    args.controller = args.controller or "pd"
    args.reference = args.reference or ("square" if args.robot == "scara2" else "move")
    _law_class(args.controller)  # an unknown law is refused before the robot is loaded
    plant, q0 = robot_plant(args)
    from flexarm import flexjoint

    notes = []  # printed once the whole set-up succeeded (a refused set-up prints its one error line only)
    if args.robot not in THESIS_ROBOTS and hasattr(flexjoint, "drive_table"):
        notes.append(flexjoint.drive_table(plant))
    ref = reference(args.reference, plant, q0, amplitude=args.amplitude, duration=args.duration)
    T = args.sample_time or DEFAULT_SAMPLE_TIME
    _check_samples(T, ref.duration)  # before the law's design and check, which work at that period
    model = plant if args.mismatch is None else plant.perturbed(args.mismatch)
    law, report = build_law(args.controller, model, sample_time=T, reference=ref)
    if report is not None:
        notes.append(str(report))
    name = f"{folder_name(args.robot)}_{args.controller}_{args.reference}"
    if args.mismatch is not None:
        name += f"_mismatch{args.mismatch:g}"
    return scenarios.Scenario(name, plant, law, ref, {"sample_time": T}), notes


# ---------------------------------------------------------------------------- outputs
#: The files a run writes into its folder; a folder holding anything else is never replaced.
RUN_FILES = ("result.npz", "metrics.json", "plots.png", "run.html")


def _check_replaceable(folder: Path) -> None:
    """Refuse, before anything runs, to replace a folder that is not a flexarm run's output."""
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise ConfigError(f"output folder {folder} exists and is not a folder; remove it or choose another --out")
    if folder.is_dir():
        foreign = sorted(p.name for p in folder.iterdir() if p.name not in RUN_FILES)
        if foreign:
            raise ConfigError(f"output folder {folder} holds files that are not a flexarm run's ({', '.join(foreign)}"
                              "); refusing to replace it: choose another --out")


def write_run(folder: Path, res, metrics: dict, *, plant=None, plots: bool = True, html: bool = True) -> Path:
    """Write one run's files as a set: into a hidden staging folder beside ``folder``, each file atomic,
    then swapped in place of ``folder`` (the previous run's set is replaced whole, never mixed). On any
    failure or Ctrl-C the staging folder is removed and ``folder`` is left as it was."""
    import shutil
    import tempfile

    from flexarm._io import atomic_write, fsync_dir

    _check_replaceable(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.", suffix=".partial"))
    try:
        res.save(stage / "result.npz")
        atomic_write(stage / "metrics.json", to_json(metrics))
        if plots:
            import matplotlib.pyplot as plt

            fig = res.plot()
            try:
                atomic_write(stage / "plots.png", lambda fh: fig.savefig(fh, format="png", dpi=110,
                                                                         bbox_inches="tight"))
            finally:
                plt.close(fig)
        if html:
            from flexarm.viz import save_html

            try:
                save_html(res, stage / "run.html", plant=plant)
            except FlexarmError as exc:
                print(f"{folder.name}: no Meshcat HTML ({exc})", file=sys.stderr)
        os.chmod(stage, 0o755 & ~_umask())
        old = None
        if folder.exists():
            old = folder.with_name(f".{folder.name}.{os.getpid()}.old")
            os.replace(folder, old)
        os.replace(stage, folder)
        fsync_dir(folder.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return folder


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _check_samples(T: float, duration: float) -> None:
    """Refuse a run of more than MAX_RUN_SAMPLES samples (e.g. --sample-time 1e-300) before it starts."""
    count = duration / T
    if not count <= MAX_RUN_SAMPLES:
        raise ConfigError(f"--sample-time {T:g} s over {duration:g} s makes {count:.3g} samples; at most "
                          f"{MAX_RUN_SAMPLES:.0e} per run")


def cmd_run(args) -> int:
    from flexarm import scenarios
    from flexarm._io import FolderLock
    from flexarm.errors import DivergenceError
    from flexarm.sim import LowPass, Sensors

    notes = []
    if args.robot or args.controller or args.reference:
        sc, notes = _custom(args)
        todo = [sc]
    else:
        for flag in ("package_dir", "lock", "ee_frame", "frequency", "mismatch", "amplitude", "start"):
            if getattr(args, flag):
                raise ConfigError(f"--{flag.replace('_', '-')} applies to custom runs (--robot/--controller) only")
        todo = [scenarios.get(name) for name in (args.scenario or DEFAULT_RUN)]
    out_root = Path(args.out)
    overrides = {"progress": not args.json}
    if args.sample_time:
        overrides["sample_time"] = args.sample_time
    if args.duration:
        overrides["duration"] = args.duration
    if args.noise:
        overrides["sensors"] = Sensors(noise={"v2": args.noise}, filters={"v2": LowPass()} if args.filter else {})
    for sc in todo:
        _check_samples(overrides.get("sample_time") or sc.settings.get("sample_time", DEFAULT_SAMPLE_TIME),
                       overrides.get("duration") or sc.settings.get("duration") or sc.reference.duration)
        _check_replaceable(out_root / folder_name(sc.name))
    rows, stopped = [], None
    with FolderLock(out_root):
        for text in notes:
            info(args, text)
        for sc in todo:
            try:
                try:
                    res = sc.run(**overrides)
                except DivergenceError as exc:
                    print(f"{sc.name}: {exc}", file=sys.stderr)
                    res = exc.result
                if res.status == "interrupted":
                    raise KeyboardInterrupt
                m = res.metrics()
                write_run(out_root / folder_name(sc.name), res, m, plant=sc.plant, plots=not args.no_plots,
                          html=not args.no_html)
            except KeyboardInterrupt:
                stopped = sc.name
                break
            rows.append((sc.name, m))
    if args.json:
        print(to_json({name: m for name, m in rows}))
    elif rows:
        print(_table(rows))
        print(f"\nresults, metrics and plots written to {out_root}/<scenario>/")
    if stopped is not None:
        print(f"flexarm: interrupted during {stopped!r}: {len(rows)} of {len(todo)} runs finished and written, "
              f"{stopped!r} and the rest not run or not written", file=sys.stderr)
        return 130
    return 0 if all(m["status"] == "ok" for _, m in rows) else 1


def cmd_sweep(args) -> int:
    import matplotlib.pyplot as plt

    from flexarm._io import FolderLock, atomic_write
    from flexarm.scenarios.studies import LAWS, square_mismatch
    from flexarm.sweep import save_table, sweep, uniform_samples
    from flexarm.viz import sweep_figure

    laws = args.law.split(",")
    unknown = [law for law in laws if law not in LAWS]
    if unknown:
        raise ConfigError(f"--law: unknown law(s) {unknown}; sweepable laws: {', '.join(LAWS)}")
    samples = []
    for law in laws:
        extra = {"law": law, "spread": args.spread, **({"duration": args.duration} if args.duration else {}),
                 **({"box": "table_6_1"} if args.table_6_1 else {})}
        samples += uniform_samples(args.samples, {}, seed=args.seed, **extra)
    out = Path(args.out)
    client = _sweep_client(args)  # a Client closes on leaving the block
    with FolderLock(out), (client if client is not None else contextlib.nullcontext()):
        table = sweep(square_mismatch, samples, client=client, n_workers=args.workers, progress=not args.json,
                      journal=out / "rows.jsonl")
        save_table(table, out / "table.csv")
        summary = sweep_summary(table, laws)
        if not (table["status"] == "ok").any():
            (out / "sweep.png").unlink(missing_ok=True)  # no stale figure beside a table it does not show
        else:
            fig = sweep_figure(table, metric="max_cartesian_error_m")
            try:
                atomic_write(out / "sweep.png", lambda fh: fig.savefig(fh, format="png", dpi=110))
            finally:
                plt.close(fig)
        atomic_write(out / "summary.json", to_json(summary))
    print(to_json(summary))
    if not args.json:
        print(f"table, summary and plot written to {out}/")
    cancelled = int((table["status"] == "cancelled").sum())
    if cancelled:
        print(f"flexarm: sweep interrupted: {cancelled} of {len(table)} runs cancelled (kept apart in the table)",
              file=sys.stderr)
        return 130
    if not (table["status"] == "ok").any():
        print("flexarm: no run of the sweep succeeded (see the error column of table.csv)", file=sys.stderr)
        return 1
    return 0


def _sweep_client(args):
    """A Client of the cluster at ``--scheduler`` (connected before any run: a wrong address is a usage error),
    or None for the local default (``--workers`` processes)."""
    if args.scheduler is None:
        return None
    if args.workers is not None:
        raise ConfigError("--workers sizes the local cluster; with --scheduler the cluster's workers run the sweep")
    from dask.distributed import Client

    try:
        return Client(args.scheduler, timeout=args.connect_timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {args.scheduler}: cannot connect ({type(exc).__name__}: {exc})") from None


def sweep_summary(table, laws) -> dict:
    """Per law: runs, ok, cancelled (never counted as failures), failed, success_rate = ok / completed
    runs (None when none completed), median and 95th percentile of the max Cartesian error [m] over ok."""
    summary = {}
    for law in laws:
        sub = table[table["p.law"] == law]
        ok = sub[sub["status"] == "ok"]
        cancelled = int((sub["status"] == "cancelled").sum())
        completed = len(sub) - cancelled
        cart = ok["max_cartesian_error_m"] if len(ok) else []
        summary[law] = {"runs": len(sub), "ok": len(ok), "cancelled": cancelled, "failed": completed - len(ok),
                        "success_rate": len(ok) / completed if completed else None,
                        "median_max_cartesian_error_m": float(np.median(cart)) if len(ok) else None,
                        "p95_max_cartesian_error_m": float(np.percentile(cart, 95)) if len(ok) else None}
    return summary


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
    """The law registry, one law a line: name, class, family, what it measures, whether it models the joint
    flexibility, description (user laws registered with ``flexarm.control.registry.register`` included)."""
    from flexarm.control import registry

    for spec in registry.specs():
        kind = "flexible" if spec.flexible_aware else "rigid/motor"
        print(f"{spec.name:20s} {spec.cls.__name__:25s} {spec.family:8s} {','.join(sorted(spec.measures)):12s} "
              f"{kind:11s} {spec.description}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``flexarm: error: ...`` on stderr, exit status 2, no usage dump."""

    def error(self, message: str):
        self.exit(2, f"flexarm: error: {message} (see {self.prog} --help)\n")


def out_folder(text: str) -> str:
    """argparse type: an output folder (may not exist yet), not an existing file."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder, got an empty string")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is an existing file, not a folder")
    return text


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text}")
    return value


def finite_option(low: float, high: float, what: str, *, open_low: bool = True, open_high: bool = True):
    """argparse type: a finite number in (low, high) (bounds open or closed as given)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        above = value > low if open_low else value >= low
        below = value < high if open_high else value <= high
        if not (np.isfinite(value) and above and below):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value

    return parse


RUN_EPILOG = """\
custom runs (--robot or --controller):
  The plant: scara2 and one_link keep the thesis tables (2.1, 2.2); any other SOURCE (a URDF path, a
  robot name of `flexarm robots`) is loaded with the options above and given realistic drives
  (flexarm.flexjoint.with_drives; --frequency = its lowest locked-rotor joint mode [Hz], default from
  the drive data); the drive table and the law's pre-run check are printed before the run.
  The law: built by its default construction from the model, the sample time and the reference, then
  checked for sampled-data stability along the reference (retuned or refused). By default every law
  gets the exact plant model: the flexible-joint laws the whole FlexibleJointArm, the rigid laws
  (computed_torque, h2_rigid, hinf_rigid) its rigid arm and rotor inertias Jm, the motor-only laws
  only what they measure. --mismatch REL gives the law plant.perturbed(REL) instead (every parameter
  REL too large, e.g. 0.1 = +10 %).
  The reference starts at the start pose (Pinocchio's neutral, mid-range where that is outside the
  limits, or --start): move = septic rest-to-rest joint move of --amplitude rad per joint (default
  min(0.4, a quarter of the range)), line = straight end-effector line of --amplitude m (default 0.1
  x the distance from the first joint) along the direction of largest mobility; --duration s
  (default 1.5). Outputs go to OUT/<robot>_<law>_<reference>/.
exit status: 0 every run ok, 1 a run diverged or failed, 2 a usage or configuration error (one line on
  stderr; --debug shows the traceback), 130 interrupted (Ctrl-C: what finished is kept and written)."""


def cmd_compile(args) -> int:
    """``flexarm compile``: build every compiled kernel of the package into the cache (``flexarm.native``)
    and print one line per kernel; exit 1 when one could not be built (its Python path is then used)."""
    import importlib

    from flexarm import native

    for module in ("flexarm.sim._native", "flexarm.observers._native", "flexarm.control._native_laws"):
        importlib.import_module(module)  # each registers its kernel
    if not native.enabled():
        print("flexarm: FLEXARM_NATIVE=0: the compiled kernels are disabled, nothing to compile")
        return 0
    failed = 0
    for what, path, error in native.build_all(jobs=args.jobs):
        if path is None:
            failed += 1
            print(f"flexarm: {what}: not built ({error}); the Python path will be used", file=sys.stderr)
        else:
            print(f"flexarm: {what}: {path}")
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flexarm", description="Motion control of robot arms with flexible joints.")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    debug = _Parser(add_help=False)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the traceback of an error")
    r = sub.add_parser("run", help="run scenarios and write metrics, plots and results", parents=[debug],
                       epilog=RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("scenario", nargs="*",
                   help="scenario names (default: the SCARA square, PD vs sliding-observer tracking)")
    r.add_argument("--robot", metavar="SOURCE",
                   help="custom run: a URDF file or a robot name (scara2, one_link, panda, ur5, ...)")
    r.add_argument("--controller", metavar="LAW", help="custom run: law (see `flexarm controllers`)")
    r.add_argument("--package-dir", action="append", metavar="DIR",
                   help="folder against which package:// mesh URIs resolve (repeatable)")
    r.add_argument("--lock", action="append", metavar="JOINT", help="joint to lock at its neutral (repeatable)")
    r.add_argument("--ee-frame", metavar="FRAME", help="end-effector frame (default: the loader's choice)")
    r.add_argument("--no-meshes", action="store_true", help="do not require the URDF's mesh files")
    r.add_argument("--frequency", type=finite_option(0, np.inf, "a finite frequency > 0 [Hz]"), metavar="HZ",
                   help="lowest locked-rotor joint-mode frequency of the drives [Hz] (default: from the drive data)")
    r.add_argument("--reference", "--trajectory", dest="reference",
                   choices=("move", "line", "square", "square_smooth"),
                   help="custom run: reference (default: square on scara2, move elsewhere)")
    r.add_argument("--amplitude", type=finite_option(0, np.inf, "a finite amplitude > 0 [rad or m]"),
                   help="move: joint amplitude [rad]; line: length [m]")
    r.add_argument("--start", metavar="Q1,Q2,...", help="custom run: start pose, comma-separated [rad or m]")
    r.add_argument("--mismatch", type=finite_option(-1, np.inf, "a finite relative error > -1"), metavar="REL",
                   help="the law gets plant.perturbed(REL) (default: the exact model; see below)")
    r.add_argument("--duration", type=positive_seconds,
                   help="simulated time [s]; of a custom move or line: its duration")
    r.add_argument("--sample-time", type=positive_seconds, help="control period [s]")
    r.add_argument("--noise", type=finite_option(0, np.inf, "a finite std >= 0 [rad/s]", open_low=False),
                   help="white noise std on the motor velocity q̇2 [rad/s]")
    r.add_argument("--filter", action="store_true", help="3rd-order Butterworth at 0.3 Nyquist on q̇2 (5.7)")
    r.add_argument("--out", default="runs", type=out_folder, help="output folder (default: runs/)")
    r.add_argument("--json", action="store_true", help="print the metrics as JSON")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    r.add_argument("--no-html", action="store_true", help="skip the Meshcat HTML")
    r.set_defaults(func=cmd_run)
    w = sub.add_parser("sweep", help="Monte Carlo over mismatched models on the SCARA square (Dask)", parents=[debug],
                       epilog="Every finished row is appended to OUT/rows.jsonl at once; rerunning with the same "
                              "--out and options skips the samples that finished (cancelled and crashed ones run "
                              "again). Exit status: 0 some runs ok, 1 none ok, 2 a usage error, 130 interrupted (the "
                              "cancelled rows are kept apart).")
    w.add_argument("--law", default="pd,computed_torque,robust,tracking,adaptive",
                   help="comma-separated laws to compare (see flexarm.scenarios.studies)")
    w.add_argument("--samples", type=positive_int, default=200, help="models drawn per law")
    w.add_argument("--spread", type=finite_option(0, 1, "a finite relative spread in [0, 1)", open_low=False),
                   default=0.5,
                   help="relative spread of every model parameter (0.5 = ±50%%)")
    w.add_argument("--table-6-1", action="store_true", help="draw models inside Table 6.1's bounds instead")
    w.add_argument("--seed", type=int, default=1)
    w.add_argument("--workers", type=positive_int, default=None, help="local worker processes (default: cores)")
    w.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing Dask cluster (e.g. tcp://host:8786, started with `dask scheduler` and "
                        "`dask worker ADDRESS`; flexarm must be importable on the workers)")
    w.add_argument("--connect-timeout", type=positive_seconds, default=30.0,
                   help="seconds to wait for --scheduler (default 30)")
    w.add_argument("--duration", type=positive_seconds, help="simulated time per run [s]")
    w.add_argument("--out", default="runs/sweep", type=out_folder)
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=cmd_sweep)
    c = sub.add_parser("compile", parents=[debug],
                       help="compile the C++ kernels now (plant step, observers, laws; otherwise on first use)")
    c.add_argument("--jobs", type=positive_int, default=2, help="compilers at a time (default 2)")
    c.set_defaults(func=cmd_compile)
    for name, fn, text in (("scenarios", cmd_scenarios, "list the scenarios"),
                           ("robots", cmd_robots, "list the named robots with their DOF"),
                           ("controllers", cmd_controllers, "list the control laws")):
        sub.add_parser(name, help=text, parents=[debug]).set_defaults(func=fn)
    __import__("flexarm.identify.cli", fromlist=["add_parser"]).add_parser(sub, parents=[debug])  # flexarm identify
    return p


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, FlexarmError) else f"{type(exc).__name__}: {text}"


_PRESSES = [0]


def _on_sigint(signum, frame) -> None:
    """SIGINT handler of the ``flexarm`` command: the first Ctrl-C stops the command (KeyboardInterrupt:
    what finished is kept and written); a second one, while it wraps up (writing, printing, closing a
    cluster), is ignored so that no traceback cuts the wrap-up short; a third one exits at once (130)."""
    _PRESSES[0] += 1
    if _PRESSES[0] == 1:
        raise KeyboardInterrupt
    if _PRESSES[0] >= 3:
        os._exit(130)
    os.write(2, b"flexarm: stopping (Ctrl-C again to quit at once)\n")  # no print: the handler may interrupt one


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"flexarm: {category.__name__}: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv=None) -> int:
    """The ``flexarm`` command. Returns the exit status: 0 ok, 1 a run diverged/failed, 2 a usage or
    configuration error (one line ``flexarm: error: ...`` on stderr; ``--debug`` re-raises), 130 Ctrl-C."""
    if argv is None:
        signal.signal(signal.SIGINT, _on_sigint)
    words = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in words
    try:
        args = build_parser().parse_args(words)
        if argv is None and not debug:  # the command itself: a notice is one line, not a source excerpt
            with warnings.catch_warnings():
                warnings.showwarning = _one_line_warning
                return args.func(args)
        return args.func(args)
    except KeyboardInterrupt:
        if debug:
            raise
        print("flexarm: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (`flexarm controllers | head`): not an error of ours
        sys.stdout = None  # nothing more is written to the closed pipe (not even at interpreter shutdown)
        return 0
    except (FlexarmError, OSError) as exc:
        if debug:
            raise
        print(f"flexarm: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    finally:
        if argv is None:  # the command is ending: a Ctrl-C now (interpreter shutdown) must not kill it by SIGINT
            signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
