"""``flexarm run --robot SOURCE --controller LAW``: any URDF file, every registered law, readable output
folders, and one-line errors (exit 2) for every bad option."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from flexarm.cli import DEFAULT_MOVE_DURATION, folder_name, law_names, main
from flexarm.sim import Result

ROBOTS = Path(__file__).parent / "robots"
IIWA = ROBOTS / "iiwa14" / "iiwa14_no_collision.urdf"
SCARA_URDF = Path(__file__).parents[1] / "src" / "flexarm" / "urdf" / "robots" / "scara2.urdf"
QUIET = ["--json", "--no-plots", "--no-html"]


def run(argv, capsys):
    """main(argv) -> (exit status, stdout, stderr); argparse's SystemExit counts as its exit status."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def check_ok(rc, out, err, name):
    assert rc == 0, err
    metrics = json.loads(out)[name]
    assert metrics["status"] == "ok"
    for key in ("max_link_error_deg", "rms_link_error_deg", "max_abs_u", "max_deflection_deg"):
        assert np.all(np.isfinite(metrics[key])), key
    assert np.isfinite(metrics["max_cartesian_error_m"])
    return metrics


#: On the 0.3 s move the quick set runs, adaptive and robust are refused on the iiwa (measured 2026-12-16:
#: retuned to 3.5 rad/s the radius is 0.999566, short of that short move's margin exp(-T/(10·0.3 s)) =
#: 0.999334; iiwa_joint_6's link mode on its spring is ≈ 1000 rad/s, joint 7's above the 1571 rad/s Nyquist
#: rate of the 2 ms hold): the slow set runs every law on the CLI's default 1.5 s move, where all pass.


#: Laws of the default run (the others are marked slow: each costs up to a minute of pre-run check and
#: retunes on this 7-DOF arm; ``pytest -m slow tests/test_cli_robot.py`` runs them).
QUICK_LAWS = ("pd", "pd_gravity", "tracking_observer")


def _law_param(law):
    return pytest.param(law, marks=[] if law in QUICK_LAWS else [pytest.mark.slow])


@pytest.mark.parametrize("law", [_law_param(law) for law in law_names()])
def test_every_registered_law_runs_on_a_vendored_urdf(law, tmp_path, capsys):
    """The acceptance run of issue 16: a public 7-DOF arm flexarm does not ship, meshes not vendored,
    default drives, default construction + pre-run check, default reference (a joint move)."""
    # the quick set on a 0.3 s move (its margin exp(-T/(10·0.3 s)) is the stricter one); the slow set on the
    # CLI's own default reference (the 1.5 s move), exactly what a user's first command runs
    duration = ["--duration", "0.3"] if law in QUICK_LAWS else []
    rc, out, err = run(["run", "--robot", str(IIWA), "--controller", law, "--no-meshes", *duration,
                        "--out", str(tmp_path), *QUIET], capsys)
    name = f"iiwa14_no_collision_{law}_move"
    m = check_ok(rc, out, err, name)
    assert len(m["max_link_error_deg"]) == 7
    assert m["duration"] == pytest.approx(0.3 if duration else DEFAULT_MOVE_DURATION)
    res = Result.load(tmp_path / name / "result.npz")
    assert res.metrics() == m and res.meta["sample_time"] == 0.002
    assert sorted(p.name for p in tmp_path.iterdir()) == [".flexarm.lock", name]


@pytest.fixture
def fixed_gains(monkeypatch):
    """The CLI's law construction replaced by fixed gains (rigid computed torque, ωn = 30 rad/s): the
    plumbing tests below do not depend on the default constructions and their pre-run check."""
    import flexarm.cli as cli
    from flexarm.control import RigidComputedTorque

    def build(name, model, *, sample_time, reference):
        assert name == "computed_torque" and sample_time == cli.DEFAULT_SAMPLE_TIME
        return RigidComputedTorque(model, kp=900.0, kv=60.0), None

    monkeypatch.setattr(cli, "build_law", build)


def test_a_relative_path_names_a_readable_folder_and_the_line_reference(tmp_path, monkeypatch, capsys,
                                                                        fixed_gains):
    """--robot ../dir/x.urdf used to write into a dot-folder; now OUT/<stem>_<law>_<reference>. The line
    reference is a straight Cartesian line of the end effector: its reference path stays on the segment
    from the start point, and the loaded arm (not the thesis table) gets drives from with_drives."""
    (tmp_path / "robots").mkdir()
    shutil.copy(SCARA_URDF, tmp_path / "robots" / "my arm.urdf")
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    rc, out, err = run(["run", "--robot", "../robots/my arm.urdf", "--controller", "computed_torque",
                        "--reference", "line", "--start", "0.3,0.9", "--amplitude", "0.05", "--duration", "0.5",
                        "--out", "runs", *QUIET], capsys)
    m = check_ok(rc, out, err, "my_arm_computed_torque_line")
    assert [p.name for p in Path("runs").iterdir() if not p.name.startswith(".flexarm")] == [
        "my_arm_computed_torque_line"]
    res = Result.load("runs/my_arm_computed_torque_line/result.npz")
    assert m["max_cartesian_error_m"] < 0.05 * 0.1  # tracks the 5 cm line within 10 %
    p = res.ee_ref
    assert np.linalg.norm(p[-1] - p[0]) == pytest.approx(0.05, rel=1e-6)
    chord = (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])
    off_line = (p - p[0]) - np.outer((p - p[0]) @ chord, chord)
    assert np.abs(off_line).max() < 1e-9  # a straight line
    assert "Ks" in err and "Jm" in err  # the drive table (on stderr, stdout being JSON)


@pytest.mark.parametrize("text, name", [("../dir/x.urdf", "x"), ("/abs/.hidden.urdf", "hidden"),
                                        ("<robot name='a'/>", "urdf"), ("panda", "panda"),
                                        ("ch5.square_pd", "ch5.square_pd"), ("...", "robot"),
                                        ("a b/c d.xml", "c_d")])
def test_folder_names_are_readable_and_never_hidden(text, name):
    assert folder_name(text) == name


BAD_RUN = [
    (["--robot", "no/such/arm.urdf"], r"no/such/arm.urdf"),
    (["--robot", "scara2", "--controller", "pdd"], r"'pdd' is not a registered law; did you mean \['pd'"),
    (["--robot", "scara2", "--sample-time", "1e-300"], r"--sample-time 1e-300 s over .* samples; at most"),
    (["--robot", "scara2", "--duration", "-1"], r"argument --duration: must be a finite time > 0"),
    (["--robot", "scara2", "--frequency", "0"], r"argument --frequency: must be a finite frequency > 0"),
    (["--robot", "scara2", "--frequency", "12"], r"--frequency does not apply to 'scara2'"),
    (["--robot", "scara2", "--mismatch", "nan"], r"argument --mismatch: must be a finite relative error > -1"),
    (["--robot", "scara2", "--reference", "spiral"], r"argument --reference/--trajectory: invalid choice: 'spiral'"),
    (["--robot", "scara2", "--start", "0.1"], r"--start must be 2 finite comma-separated joint positions"),
    (["--robot", "scara2", "--start", "0.1,9"], r"--start: joint 'joint2' = 9 is outside its limits"),
    (["--robot", "one_link", "--reference", "square"], r"--reference square is defined for the 2-link SCARA only"),
    (["--robot", "one_link", "--amplitude", "7"], r"--amplitude 7: joint 'joint1' cannot move that far"),
    (["--robot", str(SCARA_URDF), "--reference", "line"], r"--reference line from the start pose \[0, 0\]: .*"
                                                          r"singularity.*choose another --start"),
    (["--robot", str(SCARA_URDF), "--lock", "nosuchjoint"], r"nosuchjoint"),
    (["--robot", str(SCARA_URDF), "--ee-frame", "nosuchframe"], r"frame 'nosuchframe' does not exist"),
    (["ch5.square_pd", "--mismatch", "0.1"], r"--mismatch applies to custom runs"),
    (["--robot", "scara2", "--bogus"], r"unrecognized arguments: --bogus"),
]


@pytest.mark.parametrize("extra, message", BAD_RUN, ids=[" ".join(a) for a, _ in BAD_RUN])
def test_a_bad_option_prints_one_line_and_exits_2(extra, message, tmp_path, capsys):
    rc, out, err = run(["run", *extra, "--out", str(tmp_path / "out"), *QUIET], capsys)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("flexarm: error: "), err
    assert "Traceback" not in err
    import re

    assert re.search(message, err), err
    assert not (tmp_path / "out").exists() or not [p for p in (tmp_path / "out").iterdir()
                                                   if not p.name.startswith(".flexarm")]


def test_out_naming_a_file_and_bad_sweep_options_exit_2(tmp_path, capsys):
    afile = tmp_path / "taken"
    afile.write_text("mine")
    cases = [(["run", "ch5.square_pd", "--out", str(afile)], "is an existing file, not a folder"),
             (["sweep", "--workers", "0"], "argument --workers: must be an integer >= 1"),
             (["sweep", "--samples", "0"], "argument --samples: must be an integer >= 1"),
             (["sweep", "--duration", "-1"], "argument --duration: must be a finite time > 0"),
             (["sweep", "--spread", "nan"], "argument --spread: must be a finite relative spread in [0, 1)"),
             (["sweep", "--law", "pd,nope", "--out", str(tmp_path / "s")], "--law: unknown law(s) ['nope']")]
    for argv, message in cases:
        rc, _, err = run(argv, capsys)
        assert rc == 2 and err.count("\n") == 1 and message in err, (argv, err)
    assert afile.read_text() == "mine"


def test_debug_shows_the_exception(tmp_path):
    from flexarm.errors import ConfigError

    with pytest.raises(ConfigError, match="not a registered law"):
        main(["run", "--robot", "scara2", "--controller", "pdd", "--out", str(tmp_path), "--debug"])
