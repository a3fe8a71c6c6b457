"""Shared fixtures: every named arm is loaded at most once per test session.

The cached arms are shared by all tests: a test must not mutate them (use ``arm.copy()`` or build a new
``RigidArm(arm.model, ...)`` instead).
"""

from __future__ import annotations

import functools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import flexarm as fa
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
    lib = _native.library() if _native.enabled() else None
    if lib is None:
        pytest.skip("native plant step unavailable (no compiler/headers, or FLEXARM_NATIVE=0)")
    return lib


# --------------------------------------------------------------------------- notebooks in the background
#: The executed-notebook runner (tests/_notebook_runner.py) started by :func:`pytest_collection_modifyitems`
#: when notebook executions are selected: {"process": Popen, "out": Path, "log": Path} (empty otherwise).
NOTEBOOK_RUN: dict = {}


def pytest_collection_modifyitems(config, items):
    """Start executing the selected notebooks in one background process as soon as they are collected.

    The suite runs on one core; the notebooks (each in its own kernel) then run on the other while the
    tests before them run, instead of one after the other at the end. tests/test_notebooks.py waits for
    each notebook's result and asserts on it (no errors in any cell)."""
    if config.option.collectonly:
        return
    paths = [item.callspec.params["path"] for item in items
             if item.nodeid.split("::")[0].endswith("test_notebooks.py")
             and getattr(item, "originalname", None) == "test_notebook_executes" and hasattr(item, "callspec")]
    if not paths:
        return
    out = Path(tempfile.mkdtemp(prefix="flexarm-notebooks-"))
    log = out / "runner.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen([sys.executable, str(Path(__file__).with_name("_notebook_runner.py")), str(out),
                                 *map(str, paths)], stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    NOTEBOOK_RUN.update(process=proc, out=out, log=log)


@pytest.fixture(scope="session")
def notebook_run():
    """The background notebook runner of this session (:data:`NOTEBOOK_RUN`; empty when none was started)."""
    return NOTEBOOK_RUN


def pytest_unconfigure(config):
    """Stop the background notebook runner (and its kernels) if the run ends before it, and remove its folder."""
    proc = NOTEBOOK_RUN.get("process")
    if proc is None:
        return
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(proc.pid, signal.SIGKILL)
    shutil.rmtree(NOTEBOOK_RUN["out"], ignore_errors=True)
    NOTEBOOK_RUN.clear()
