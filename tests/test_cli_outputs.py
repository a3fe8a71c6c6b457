"""Crash-safe outputs: atomic files, a run's files as a set, the folder lock, a full disk, Ctrl-C in
``flexarm run`` (in-process and a SIGINT to a real subprocess), and ``Result.load`` on hostile files."""

from __future__ import annotations

import errno
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flexarm._io import LOCK_NAME, FolderLock, atomic_write
from flexarm.cli import main
from flexarm.errors import ConfigError
from flexarm.sim import Result

QUIET = ["--json", "--no-html"]


def files(folder: Path) -> list[str]:
    """Every entry under ``folder``, hidden ones included (staging folders, temp files)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def short_result():
    import flexarm.scenarios as S

    return S.get("ch5.square_pd").run(duration=0.1)


# ---------------------------------------------------------------------------- atomic files, sets, lock
def test_atomic_write_leaves_the_old_file_or_the_new_one(tmp_path):
    path = atomic_write(tmp_path / "a.json", '{"v": 1}')
    assert path.read_text() == '{"v": 1}' and oct(path.stat().st_mode & 0o777) != "0o600"

    def failing(fh):
        fh.write(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        atomic_write(tmp_path / "a.json", failing)
    with pytest.raises(OSError, match="No space left"):
        atomic_write(tmp_path / "b.json", failing)
    assert path.read_text() == '{"v": 1}' and files(tmp_path) == ["a.json"]


def test_a_full_disk_leaves_no_empty_file_and_the_previous_run_intact(tmp_path, monkeypatch, capsys):
    """A full disk surfacing at fsync (delayed allocation) used to leave a 0-byte metrics.json: now one
    error line, exit 2, and the folder exactly as the previous run left it."""
    argv = ["run", "ch5.square_pd", "--duration", "0.2", "--out", str(tmp_path), *QUIET, "--no-plots"]
    assert main(argv) == 0
    folder = tmp_path / "ch5.square_pd"
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    capsys.readouterr()

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "flexarm: error: OSError: [Errno 28] No space left on device" in err
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert files(tmp_path) == [LOCK_NAME, "ch5.square_pd", "ch5.square_pd/metrics.json", "ch5.square_pd/result.npz"]
    # and into an empty folder: nothing at all is left
    monkeypatch.setattr(os, "fsync", full)
    assert main(["run", "ch5.square_pd", "--duration", "0.2", "--out", str(tmp_path / "fresh"), *QUIET,
                 "--no-plots"]) == 2
    monkeypatch.undo()
    assert files(tmp_path / "fresh") == [LOCK_NAME]


def test_a_rerun_replaces_the_whole_set_and_a_foreign_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "ch5.square_pd"
    assert main(["run", "ch5.square_pd", "--duration", "0.2", "--out", str(tmp_path), *QUIET]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.json", "plots.png", "result.npz"]
    first = json.loads((folder / "metrics.json").read_text())
    assert main(["run", "ch5.square_pd", "--duration", "0.1", "--out", str(tmp_path), *QUIET, "--no-plots"]) == 0
    # no plots.png of the previous run beside the new metrics: the set was replaced whole
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.json", "result.npz"]
    second = json.loads((folder / "metrics.json").read_text())
    assert first["duration"] == pytest.approx(0.2) and second["duration"] == pytest.approx(0.1)
    assert Result.load(folder / "result.npz").metrics() == second
    (folder / "notes.txt").write_text("my notes")
    capsys.readouterr()
    assert main(["run", "ch5.square_pd", "--duration", "0.1", "--out", str(tmp_path), *QUIET]) == 2
    err = capsys.readouterr().err
    assert "holds files that are not a flexarm run's (notes.txt); refusing to replace it" in err
    assert (folder / "notes.txt").read_text() == "my notes" and not [p for p in tmp_path.iterdir()
                                                                     if p.name.endswith((".partial", ".old"))]


def test_two_runs_into_one_folder_do_not_mix(tmp_path, capsys):
    with FolderLock(tmp_path):  # another command holds the folder
        assert main(["run", "ch5.square_pd", "--duration", "0.1", "--out", str(tmp_path), *QUIET]) == 2
        assert "another flexarm command is writing into this folder" in capsys.readouterr().err
        assert files(tmp_path) == [LOCK_NAME]
        with pytest.raises(ConfigError, match="lock file"):
            FolderLock(tmp_path).__enter__()
    assert main(["run", "ch5.square_pd", "--duration", "0.1", "--out", str(tmp_path), *QUIET, "--no-plots"]) == 0


# ---------------------------------------------------------------------------- Ctrl-C
def test_ctrl_c_while_plotting_stops_the_command_and_writes_nothing_half(tmp_path, monkeypatch, capsys):
    """Ctrl-C during the second scenario's plot: the first scenario's set is kept, the second's staging
    folder removed, the third never run; exit 130 and the finished rows printed."""
    calls = []

    def plot(self, path=None):
        calls.append(self.meta.get("controller"))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(self, path)

    original = Result.plot
    monkeypatch.setattr(Result, "plot", plot)
    rc = main(["run", "ch5.square_pd", "ch5.square_computed_torque", "ch5.r2_exact", "--duration", "0.1",
               "--out", str(tmp_path), *QUIET])
    cap = capsys.readouterr()
    assert rc == 130 and len(calls) == 2
    assert list(json.loads(cap.out)) == ["ch5.square_pd"]
    assert "interrupted during 'ch5.square_computed_torque': 1 of 3 runs finished and written" in cap.err
    assert files(tmp_path) == [LOCK_NAME, "ch5.square_pd", "ch5.square_pd/metrics.json", "ch5.square_pd/plots.png",
                               "ch5.square_pd/result.npz"]


SLOW_RUN = textwrap.dedent("""
    import sys
    import numpy as np
    import flexarm.scenarios as S
    from flexarm.control import MotorPD
    from flexarm.flexjoint import thesis
    from flexarm.trajectories import rest_to_rest

    @S.scenario("test.slow", "a long run (10 s at 0.1 ms)")
    def slow():
        plant = thesis.scara2()
        return S.Scenario("test.slow", plant, MotorPD(plant), rest_to_rest(np.zeros(2), np.full(2, 0.3), 10.0),
                          {"sample_time": 1e-4})

    from flexarm.cli import main
    sys.argv = ["flexarm", "run", "ch5.square_pd", "test.slow", "ch5.square_computed_torque",
                "--out", sys.argv[1], "--no-html", "--no-plots"]
    sys.exit(main())
""")


def _start(tmp_path):
    script = tmp_path / "slow_run.py"
    script.write_text(SLOW_RUN)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while not (out / "ch5.square_pd" / "metrics.json").exists():  # the first run finished: now in the slow one
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the first run did not finish: {proc.communicate()}")
        time.sleep(0.05)
    time.sleep(0.5)
    return proc, out


@pytest.mark.parametrize("presses", [1, 2])
def test_sigint_stops_a_real_flexarm_run(tmp_path, presses):
    """SIGINT to a `flexarm run` of three scenarios during the (long) second one: the command stops at once
    (the third never runs), keeps the first's files, writes nothing of the second, exits 130; a second
    SIGINT right after leaves no traceback either."""
    proc, out = _start(tmp_path)
    t0 = time.monotonic()
    for _ in range(presses):
        os.kill(proc.pid, signal.SIGINT)
        time.sleep(0.05)
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("flexarm run did not stop on SIGINT within 60 s")
    assert proc.returncode == 130, stderr
    assert time.monotonic() - t0 < 30
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    assert "interrupted" in stderr
    assert "ch5.square_pd" in stdout and "ch5.square_computed_torque" not in stdout
    assert files(out) == [LOCK_NAME, "ch5.square_pd", "ch5.square_pd/metrics.json", "ch5.square_pd/result.npz"]
    assert Result.load(out / "ch5.square_pd" / "result.npz").status == "ok"


# ---------------------------------------------------------------------------- Result.load on hostile files
def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def _write(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _npy(arr) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _header(members) -> dict:
    return json.loads(np.load(io.BytesIO(members["__header__.npy"])).tobytes())


def _with_header(members, header) -> dict:
    return {**members, "__header__.npy": _npy(np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))}


def test_an_edited_status_or_robot_is_refused(short_result, tmp_path):
    members = _members(short_result.save(tmp_path / "r.npz"))
    assert Result.load(tmp_path / "r.npz").status == "ok"
    for key, value in (("status", "ok-edited"), ("robot", "panda")):
        header = _header(members)
        header["meta"][key] = value
        path = _write(tmp_path / f"edit_{key}.npz", _with_header(members, header))
        with pytest.raises(ConfigError, match=r"integrity check failed \(SHA-256 mismatch\).*edited"):
            Result.load(path)


@pytest.mark.parametrize("case, message", [
    ("not json", "malformed Result header"),
    ("a list", "malformed Result header .a JSON list"),
    ("no sha256", "'sha256' missing"),
    ("no meta", "'meta' missing"),
    ("meta a string", "'meta' missing or not a dict"),
    ("version 1", "version 1 is not flexarm.Result version 2"),
    ("no header", "no header"),
])
def test_malformed_headers_are_config_errors(case, message, short_result, tmp_path):
    members = _members(short_result.save(tmp_path / "r.npz"))
    header = _header(members)
    raw = {"not json": b"{oops", "a list": b"[1, 2]"}
    if case in raw:
        members["__header__.npy"] = _npy(np.frombuffer(raw[case], dtype=np.uint8))
    elif case == "no header":
        del members["__header__.npy"]
    else:
        {"no sha256": lambda: header.pop("sha256"), "no meta": lambda: header.pop("meta"),
         "meta a string": lambda: header.update(meta="x"), "version 1": lambda: header.update(version=1)}[case]()
        members = _with_header(members, header)
    with pytest.raises(ConfigError, match=message):
        Result.load(_write(tmp_path / "bad.npz", members))


def _resigned(members: dict[str, bytes]) -> dict[str, bytes]:
    """The archive with its digest recomputed: only the layout checks can refuse it."""
    from flexarm.sim.result import _digest

    arrays = {k[:-4]: np.load(io.BytesIO(v), allow_pickle=True)  # our own test data
              for k, v in members.items() if k != "__header__.npy"}
    header = _header(members)
    header["sha256"] = _digest(arrays, header["meta"])
    return _with_header(members, header)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.pop("x.npy"), "'x' is missing"),
    (lambda m: m.update({"ref.q.npy": _npy(np.zeros((3, 2)))}), r"'ref.q' has shape \(3, 2\).*ragged"),
    (lambda m: m.update({"ee.npy": _npy(np.zeros((51, 2)))}), r"'ee' has shape \(51, 2\)"),
    (lambda m: m.update({"x.npy": _npy(np.zeros((51, 5)))}), "x has 5 columns for n = 2"),
    (lambda m: m.update({"junk.npy": _npy(np.zeros(51))}), "unexpected array 'junk'"),
    (lambda m: m.update({"y.q2.npy": _npy(np.array([{"a": 1}], dtype=object))}), "dtype object"),
])
def test_missing_and_ragged_arrays_are_config_errors(edit, message, short_result, tmp_path):
    members = _members(short_result.save(tmp_path / "r.npz"))
    assert np.load(io.BytesIO(members["t.npy"])).shape == (51,)
    edit(members)
    with pytest.raises(ConfigError, match=message):
        Result.load(_write(tmp_path / "bad.npz", _resigned(members) if "__header__.npy" in members else members))


def test_a_zip_bomb_is_refused_before_inflating(short_result, tmp_path, monkeypatch):
    """An array of zeros 1.6x the default limit deflates to a thousandth of it: refused from the sizes the
    archive declares, before anything is inflated (bounded in time and memory). The default limit is lowered
    to 100 MB for the test (deflating a 1.6 GB bomb took 13 s of the suite); the path is the default one."""
    import flexarm.sim.result as result_module

    monkeypatch.setattr(result_module, "MAX_RESULT_BYTES", 100_000_000)
    members = _members(short_result.save(tmp_path / "r.npz"))
    bomb = tmp_path / "bomb.npz"
    size = 160_000_000
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        with zf.open("internals.big.npy", "w", force_zip64=True) as fh:
            header = io.BytesIO()
            np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                          "shape": (size // 8,)})
            fh.write(header.getvalue())
            chunk = bytes(2**24)
            for _ in range(size // len(chunk)):
                fh.write(chunk)
    assert bomb.stat().st_size < size / 500
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=r"declares \d+ bytes uncompressed, more than max_bytes"):
        Result.load(bomb)
    assert time.monotonic() - t0 < 2.0
    # a member whose .npy header claims more than the member holds
    lying = dict(members)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
    lying["internals.big.npy"] = header.getvalue() + bytes(64)
    with pytest.raises(ConfigError, match=r"declares shape \(1000000000000,\) .* holds"):
        Result.load(_write(tmp_path / "lying.npz", lying))
