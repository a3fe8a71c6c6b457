"""Every notebook executes top to bottom, and notebooks are kept in git with their outputs cleared.

The notebooks are executed by tests/_notebook_runner.py, a background job of tests/conftest.py started as
soon as these tests are collected (the notebooks run on the second core while the rest of the suite
runs); each test waits for its notebook's result. Run alone (no background job), a test executes its
notebook itself with the same runner code.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import nbformat
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import _notebook_runner  # tests/ is not a package: the runner is imported by path

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "notebooks/ is empty"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_outputs_are_cleared_in_git(path):
    nb = nbformat.read(path, as_version=4)
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not dirty, f"{path.name}: cells {dirty} carry outputs; clear them (e.g. `make notebooks-clean`)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, background):
    job = background.get("notebooks")
    if job is None:  # run alone: execute it here, with the same runner
        status, folder = _notebook_runner.run(path, tmp_path), tmp_path
    else:
        status, folder = _background_result(path, job), job.out / "notebooks"
    assert status["exception"] is None, f"{path.name}: {status['exception']}"
    assert not status["errors"], f"{path.name}: {status['errors']}"
    nb = nbformat.read(folder / f"{path.stem}.ipynb", as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.execution_count for c in code), f"{path.name}: not every code cell ran"
    print(f"\n{path.name} executed in {status['elapsed']:.0f} s")


#: How long a test waits for the background runner to finish its notebook [s] (each cell has 600 s).
WAIT_S = 1800


def _background_result(path: Path, job) -> dict:
    """The background runner's status of ``path`` once written; fails if the runner exited before it."""
    done = job.out / "notebooks" / f"{path.stem}.json"
    deadline = time.monotonic() + WAIT_S
    while not done.exists():
        if job.done.is_set() and not done.exists():
            pytest.fail(f"the notebook runner exited ({job.returncode}) before {path.name}: {job.output()[-4000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"{path.name} did not finish within {WAIT_S} s in the background runner")
        time.sleep(0.2)
    return json.loads(done.read_text(encoding="utf-8"))
