"""The ``flexarm`` command: listings and ``run`` (files written, JSON printed, exit status)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from flexarm import scenarios
from flexarm.cli import main
from flexarm.control import CATALOG
from flexarm.sim import Result


def test_robots(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert re.match(r"robot\s+DOF\s+nq\s+cont\.\s+source\s+note", out[0])
    rows = {line.split()[0]: line.split() for line in out[1:]}
    assert rows["one_link"][1:5] == ["1", "1", "0", "bundled"]
    assert rows["scara2"][1:5] == ["2", "2", "0", "bundled"]
    assert rows["panda"][1:5] == ["7", "7", "0", "example-robot-data"]
    assert "Table 2.2" in " ".join(rows["scara2"])


def test_controllers(capsys):
    assert main(["controllers"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split()[1] for line in out}
    assert rows == {name: cls.__name__ for name, (cls, _) in CATALOG.items()}
    fields = {line.split()[0]: line.split()[2:5] for line in out}
    assert fields["tracking_observer"] == ["ch5", "a2,q2,v2", "flexible"]
    assert fields["pd"] == ["baseline", "q2,v2", "rigid/motor"]
    assert rows["pd"] == "MotorPD" and rows["pd_gravity"] == "PDGravity"
    assert rows["computed_torque"] == "RigidComputedTorque"


def test_scenarios(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out.splitlines()
    listed = {line.split()[0]: line.split(maxsplit=1)[1] for line in out}
    assert listed == scenarios.names()
    assert {"ch5.square_pd", "ch5.square_computed_torque", "demo.panda_pd_gravity"} <= set(listed)
    assert "Kp=100, Kv=2" in listed["ch5.square_pd"]


def test_run_writes_result_and_metrics_and_prints_matching_json(tmp_path, capsys):
    rc = main(["run", "ch5.square_pd", "--out", str(tmp_path), "--json", "--no-plots", "--no-html"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    folder = tmp_path / "ch5.square_pd"
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.json", "result.npz"]
    res = Result.load(folder / "result.npz")
    assert res.status == "ok" and res.meta["controller"] == "MotorPD" and len(res.t) == 801
    assert printed == {"ch5.square_pd": res.metrics()}  # exact: floats survive JSON
    assert json.loads((folder / "metrics.json").read_text()) == res.metrics()
    m = printed["ch5.square_pd"]
    assert m["max_link_error_deg"] == pytest.approx([0.5166, 0.4521], rel=0.02)
    assert m["max_cartesian_error_m"] == pytest.approx(4.407e-3, rel=0.02)


def test_run_reports_a_diverged_custom_run(tmp_path, capsys):
    """Motor PD designed (default construction) for a model 11 times too heavy (--mismatch 10), run at 10 ms on
    the true one-link arm: the designer's check passes, the truth diverges. Message with the time and the
    joint on stderr, the partial result still saved, exit status 1."""
    rc = main(["run", "--robot", "one_link", "--controller", "pd", "--sample-time", "0.01", "--mismatch", "10",
               "--out", str(tmp_path), "--json", "--no-plots", "--no-html"])
    cap = capsys.readouterr()
    assert rc == 1
    name = "one_link_pd_move_mismatch10"
    assert re.search(name + r": simulation diverged at t = [\d.]+ s.*joint 'joint1'", cap.err)
    printed = json.loads(cap.out)[name]
    assert printed["status"] == "diverged"
    res = Result.load(tmp_path / name / "result.npz")
    assert res.status == "diverged" and res.meta["sample_time"] == 0.01
    assert printed == res.metrics()


def test_unknown_scenario(tmp_path, capsys):
    rc = main(["run", "ch5.square_pdd", "--out", str(tmp_path), "--json"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert re.match(r"flexarm: error: unknown scenario 'ch5.square_pdd'; did you mean \['ch5.square_pd'", err)
    with pytest.raises(LookupError, match="unknown scenario"):  # --debug: the exception itself
        main(["run", "ch5.square_pdd", "--out", str(tmp_path), "--debug"])


@pytest.mark.parametrize("flag, value", [("--sample-time", "0"), ("--sample-time", "-0.002"), ("--duration", "0"),
                                         ("--duration", "nan")])
def test_run_rejects_non_positive_times(tmp_path, capsys, flag, value):
    """0 used to read as "not given" and silently ran at the scenario's own setting."""
    with pytest.raises(SystemExit) as info:
        main(["run", "ch5.square_pd", flag, value, "--out", str(tmp_path), "--json"])
    assert info.value.code == 2
    assert f"argument {flag}: must be a finite time > 0 [s], got {value}" in capsys.readouterr().err
    assert not (tmp_path / "ch5.square_pd").exists()


def test_sweep_command_writes_table_summary_and_plot(tmp_path, capsys):
    import json

    from flexarm.cli import main

    rc = main(["sweep", "--law", "pd,robust", "--samples", "2", "--duration", "0.1", "--out", str(tmp_path),
               "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["pd"]["runs"] == 2 and summary["robust"]["ok"] == 2
    assert (tmp_path / "table.csv").exists() and (tmp_path / "sweep.png").exists()
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_json_output_is_strict_when_a_metric_is_not_finite():
    """A run whose law returned NaN keeps that torque in its partial Result (max_abs_u NaN): metrics.json
    and the --json output write it as null, never as the non-JSON token NaN."""
    from flexarm.cli import to_json

    text = to_json({"max_abs_u": np.array([1.5, np.nan]), "rms": float("inf"), "status": "diverged", "n": 3})
    assert json.loads(text) == {"max_abs_u": [1.5, None], "rms": None, "status": "diverged", "n": 3}
    assert "NaN" not in text and "Infinity" not in text
