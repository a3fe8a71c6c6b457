"""Shared fixtures: every named arm is loaded at most once per test session.

The cached arms are shared by all tests: a test must not mutate them (use ``arm.copy()`` or build a new
``RigidArm(arm.model, ...)`` instead).
"""

from __future__ import annotations

import os

# Single-threaded BLAS for the session and everything it starts (CLI subprocesses, the background docs build
# and notebook kernels inherit it), set before numpy loads OpenBLAS: the suite runs on one core beside the
# background jobs on the other, and OpenBLAS's worker threads, left spinning after each LAPACK call, took
# that core from them (the so101 any-URDF test: 56-59 s in the suite, 21 s with one BLAS thread; the whole
# suite 8.5-9.3 min -> 7.5 min on the 2-core machine). An inherited setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import functools
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import flexarm as fa
from _cases import library_or_skip
from flexarm.flexjoint import thesis
from flexarm.sim import _native
from flexarm.trajectories import cartesian_square


@functools.cache
def _load(name: str) -> fa.RigidArm:
    return fa.load(name)


@pytest.fixture(scope="session")
def get_arm():
    """``get_arm(name)`` -> the session's cached ``fa.load(name)``."""
    return _load


@pytest.fixture(scope="module")
def scara():
    """The thesis SCARA of Table 2.2 (a fresh plant per test module)."""
    return thesis.scara2()


@pytest.fixture(scope="module")
def square():
    """The literal 5.7 square (one lap)."""
    return cartesian_square(profile="literal")


@pytest.fixture(scope="module")
def lib():
    """The compiled plant step's library (the test is skipped where it cannot be built or is disabled)."""
    return library_or_skip(_native, "native plant step")


@pytest.fixture(scope="module")
def sliding_kernels():
    """The compiled chapter-5 kernels' library (observers and tracking laws; the test is skipped where it cannot
    be built or is disabled)."""
    from flexarm.observers import _native as _sliding

    return library_or_skip(_sliding, "compiled sliding observer kernels")


@pytest.fixture(scope="module")
def ch5_moves():
    """{"scara2", "panda"}: (plant, reference) of the compiled chapter-5 tests: the thesis SCARA and the flexible
    panda, each a 0.4 s rest-to-rest move (order 9)."""
    from flexarm.scenarios.baselines import flexible_panda
    from flexarm.trajectories import rest_to_rest

    scara = thesis.scara2()
    q0 = np.array([0.3, 0.9])
    panda, p0 = flexible_panda()
    return {"scara2": (scara, rest_to_rest(q0, q0 + np.array([0.4, -0.5]), 0.4, order=9)),
            "panda": (panda, rest_to_rest(p0, p0 + 0.3 * np.array([1, -1, 1, -1, 1, -1, 1]), 0.4, order=9))}

# --------------------------------------------------------------------------- background jobs
# The suite runs on one core. The two long subprocess jobs it checks, the documentation build
# (tests/test_docs.py) and the notebook executions (tests/test_notebooks.py), run one after the other in
# the background on the second core, started as soon as their tests are collected; each test waits for its
# job's result and asserts on it (run alone, a test does its job itself).


class Job:
    """One background command: started by :func:`_run_jobs` in turn, ``done`` set when it has exited."""

    def __init__(self, name: str, argv: list[str], out: Path):
        self.name, self.argv, self.out = name, argv, out
        self.log = out / f"{name}.log"
        self.process: subprocess.Popen | None = None
        self.returncode: int | None = None
        self.elapsed: float | None = None
        self.done = threading.Event()

    def wait(self, timeout: float) -> bool:
        """True once the job has exited (within ``timeout`` seconds)."""
        return self.done.wait(timeout)

    def output(self) -> str:
        return self.log.read_text(encoding="utf-8", errors="replace") if self.log.is_file() else ""


#: The background jobs of this session by name ("docs", "notebooks"); empty when none was selected.
JOBS: dict[str, Job] = {}
_STOP = threading.Event()


def docs_command(out: Path) -> list[str]:
    """The documentation build as tests/test_docs.py checks it: HTML into ``out``, warnings as errors, no saved
    environment (the generated stubs go to docs/api, git-ignored, as with ``make docs``)."""
    docs = Path(__file__).parents[1] / "docs"
    return [sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-E", "-q", str(docs), str(out)]


def _run_jobs(jobs: list[Job]) -> None:
    for job in jobs:
        if _STOP.is_set():
            job.done.set()
            continue
        t0 = time.monotonic()
        try:
            with open(job.log, "wb") as fh:
                job.process = subprocess.Popen(job.argv, stdout=fh, stderr=subprocess.STDOUT,
                                               start_new_session=True)
                job.returncode = job.process.wait()
        except OSError as exc:  # could not start: the waiting test fails at once with this in the log
            job.returncode = -1
            job.log.write_text(f"could not start {job.argv[:3]}: {exc}", encoding="utf-8")
        finally:
            job.elapsed = time.monotonic() - t0
            job.done.set()


def pytest_collection_finish(session):
    """Start the background jobs the selected tests need (after ``-k``/``-m`` deselection): the docs build when
    tests/test_docs.py's site is used, then the selected notebooks (tests/_notebook_runner.py, one kernel at
    a time)."""
    items = session.items
    if session.config.option.collectonly or not items:
        return
    out = None
    jobs = []
    if any(item.nodeid.split("::")[0].endswith("test_docs.py") and "site" in getattr(item, "fixturenames", ())
           for item in items):
        out = Path(tempfile.mkdtemp(prefix="flexarm-background-"))
        jobs.append(Job("docs", docs_command(out / "html"), out))
    paths = [item.callspec.params["path"] for item in items
             if item.nodeid.split("::")[0].endswith("test_notebooks.py")
             and getattr(item, "originalname", None) == "test_notebook_executes" and hasattr(item, "callspec")]
    if paths:
        out = out or Path(tempfile.mkdtemp(prefix="flexarm-background-"))
        jobs.append(Job("notebooks", [sys.executable, str(Path(__file__).with_name("_notebook_runner.py")),
                                      str(out / "notebooks"), *map(str, paths)], out))
    if jobs:
        JOBS.update({job.name: job for job in jobs})
        threading.Thread(target=_run_jobs, args=(jobs,), name="flexarm-background", daemon=True).start()


@pytest.fixture(scope="session")
def background():
    """The background jobs of this session (:data:`JOBS`; empty when none was started)."""
    return JOBS


def pytest_unconfigure(config):
    """Stop the background jobs (and their children: kernels, workers) if the run ends before them, and
    remove their folder."""
    _STOP.set()
    folders = set()
    for job in JOBS.values():
        folders.add(job.out)
        proc = job.process
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(proc.pid, signal.SIGKILL)
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
    JOBS.clear()
