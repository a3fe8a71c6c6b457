"""``flexarm identify``: the identification chain on the command line.

    flexarm identify --robot SOURCE [--data FILE [--validation FILE]] [--json] [--out DIR] ...
    flexarm identify --robot SOURCE --route frequency [--data POSE.csv ...] [--inertia fit|given] [--json] ...

Without ``--data`` the chain runs on the simulated arm: the robot's flexible plant (scara2 / one_link keep the
thesis tables, any other SOURCE gets :func:`flexarm.flexjoint.with_drives`), a designed Fourier excitation
under PD + gravity with realistic sensing (1 kHz, 2^17-count motor and 2^20-count link encoders, motor-torque
noise 0.2 % of the effort limit), a second random excitation for validation. With ``--data`` the file (CSV or
Parquet, columns of :mod:`flexarm.identify.data`) is identified against the robot's kinematics. The report
(report.json, report.txt, identification.png and, for simulated runs, the data sets as CSV) is written to
OUT/identify_<robot>/; ``--json`` prints report.json (estimates with std and, on simulated data, the
``relative_error`` of each identified quantity).

``--route frequency`` is the motor-side-only route (:mod:`flexarm.identify.frequency`) on the simulated arm:
multisine torques added to PD + gravity at ``--configurations`` poses, motor encoders and torques only, the
matrix two-mass model fitted to the frequency responses; ``--json`` gives ``relative_error.stiffness`` and
``relative_error.rotor_inertia`` (and ``motor_damping``, ``link_damping``, ``link_inertia_seen``); with
``--data`` (repeatable, one log per pose, each with its ``<stem>.frequency.json`` sidecar of
:func:`flexarm.identify.frequency.save_experiment`) it identifies those logs instead.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EPILOG = """\
The robot options are those of `flexarm run`. Data files hold one row per sample with the columns t,
q2_<joint>, u_<joint> (required, link level: q2 = motor angle / gear ratio [rad], u [N m]) and q1_<joint> (link
encoders, needed for Ks), optionally v1_, v2_, tau_ (joint-torque sensors), for every joint of the robot.
exit status: 0 ok, 2 a usage, data or configuration error (one line on stderr; --debug shows the traceback)."""


def add_parser(subparsers, parents=()) -> argparse.ArgumentParser:
    """Register ``identify`` on the ``flexarm`` sub-command parsers."""
    from flexarm.cli import finite_option, out_folder, positive_int, positive_seconds

    p = subparsers.add_parser("identify", help="identify the flexible-joint model (Ks, Jm, D, Dm, base parameters)",
                              parents=list(parents), epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot", metavar="SOURCE", required=True,
                   help="a URDF file or a robot name (scara2, one_link, panda, ur5, ...)")
    p.add_argument("--data", metavar="FILE", action="append",
                   help="identify this log (CSV, Parquet, or a ROS 2 bag folder with JointState topics /motor_states "
                   "and /joint_states) instead of a simulated run; with --route frequency one per pose "
                   "(repeatable), each with its FILE-stem.frequency.json sidecar")
    p.add_argument("--validation", metavar="FILE", help="a second log to validate on (with --data)")
    p.add_argument("--package-dir", action="append", metavar="DIR",
                   help="folder against which package:// mesh URIs resolve (repeatable)")
    p.add_argument("--lock", action="append", metavar="JOINT", help="joint to lock at its neutral (repeatable)")
    p.add_argument("--ee-frame", metavar="FRAME", help="end-effector frame (default: the loader's choice)")
    p.add_argument("--no-meshes", action="store_true", help="do not require the URDF's mesh files")
    p.add_argument("--frequency", type=finite_option(0, float("inf"), "a finite frequency > 0 [Hz]"), metavar="HZ",
                   help="simulated drives: lowest joint-mode frequency [Hz] (default: from the drive data)")
    p.add_argument("--sample-time", type=positive_seconds, default=1e-3, help="simulated run: sample time [s]")
    p.add_argument("--periods", type=finite_option(0, float("inf"), "a finite number of periods > 0"), default=2.0,
                   help="simulated run: excitation periods (5 s each; default 2)")
    p.add_argument("--iterations", type=positive_int, default=5, help="excitation optimiser iterations")
    p.add_argument("--exact", action="store_true",
                   help="simulated run: ideal sensors and the plant's exact accelerations (recovery to rounding)")
    p.add_argument("--method", choices=("ls", "wls"), default="wls", help="least squares or weighted (default)")
    p.add_argument("--route", choices=("time", "frequency"), default="time",
                   help="time: the inverse dynamic model on motor and link data (default); frequency: Ks, Jm from "
                   "motor-side frequency responses only")
    p.add_argument("--configurations", type=positive_int, default=2, metavar="C",
                   help="frequency route: poses at which the arm is held (default 2)")
    p.add_argument("--inertia", choices=("fit", "given"), default="fit",
                   help="frequency route: fit the link inertia M(q0) of each pose (default) or take the URDF's")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs", type=out_folder, help="output folder (default: runs/)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figure")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_identify, start=None)
    return p


def cmd_identify(args) -> int:
    from flexarm.cli import folder_name, info, robot_plant
    from flexarm.errors import ConfigError
    from flexarm.identify.data import load, load_bag
    from flexarm.identify.report import identify, simulated_chain

    if args.validation and not args.data:
        raise ConfigError("--validation needs --data (a simulated run makes its own validation experiment)")
    plant, _ = robot_plant(args)
    if args.route == "frequency":
        from flexarm.identify.frequency import load_experiment
        from flexarm.identify.report import frequency_identify, simulated_frequency_chain

        if args.validation:
            raise ConfigError("--validation is for the time route (the frequency route validates on its residual)")
        if args.data:
            data = [load_experiment(path, plant.arm.joint_names) for path in args.data]
            report = frequency_identify(plant.arm, data, inertia=args.inertia)
        else:
            info(args, repr(plant))
            periods = None if args.periods == 2.0 else max(2, round(args.periods))
            report = simulated_frequency_chain(plant, count=args.configurations, sample_time=args.sample_time,
                                               periods=periods, inertia=args.inertia, exact=args.exact,
                                               seed=args.seed)
        return emit(args, report, Path(args.out) / f"identify_{folder_name(args.robot)}_frequency")
    if args.data and len(args.data) > 1:
        raise ConfigError("the time route identifies one log (--data once; --validation for a second)")
    if args.data:
        def read(path):  # a folder is a ROS 2 bag (default topics of flexarm.identify.data.BAG_TOPICS)
            return (load_bag if Path(path).is_dir() else load)(path, joint_names=plant.arm.joint_names)

        data = read(args.data[0])
        validation = read(args.validation) if args.validation else None
        report = identify(plant.arm, data, validation=validation, method=args.method)
    else:
        info(args, repr(plant))
        report = simulated_chain(plant, sample_time=args.sample_time, periods=args.periods,
                                 iterations=args.iterations, exact=args.exact, seed=args.seed, method=args.method)
    return emit(args, report, Path(args.out) / f"identify_{folder_name(args.robot)}")


def emit(args, report, folder: Path) -> int:
    """Write ``report`` into ``folder`` and print it (its JSON summary with ``--json``, the text otherwise)."""
    from flexarm.cli import to_json

    summary = report.to_dict()
    summary["files"] = [str(p) for p in write_report(folder, report, plots=not args.no_plots,
                                                     data_files=not args.data)]
    if args.json:
        print(to_json(summary))
    else:
        print(report.text())
        print(f"written to {folder}/")
    sys.stdout.flush()
    return 0


def write_report(folder: Path, report, *, plots: bool = True, data_files: bool = True) -> list[Path]:
    """report.json, report.txt, identification.png (and estimation.csv, validation.csv of a simulated run; of a
    simulated frequency run pose<k>.csv with its pose<k>.frequency.json), each written atomically into ``folder``."""
    from flexarm._io import atomic_write
    from flexarm.cli import to_json

    folder.mkdir(parents=True, exist_ok=True)
    files = [atomic_write(folder / "report.json", to_json(report.to_dict())),
             atomic_write(folder / "report.txt", report.text() + "\n")]
    if data_files and not hasattr(report, "validation_data"):  # a frequency report: one experiment per pose
        from flexarm.identify.frequency import save_experiment

        for c, d in enumerate(report.data):
            files += save_experiment(d, folder / f"pose{c + 1}.csv")
    elif data_files:
        files.append(report.data.save(folder / "estimation.csv"))
        if report.validation_data is not None:
            files.append(report.validation_data.save(folder / "validation.csv"))
    if plots:
        import matplotlib.pyplot as plt

        fig = report.figure()
        try:
            files.append(atomic_write(folder / "identification.png",
                                      lambda fh: fig.savefig(fh, format="png", dpi=100, bbox_inches="tight")))
        finally:
            plt.close(fig)
    return files
