"""Execute notebooks top to bottom, one after the other, and write what happened.

``python tests/_notebook_runner.py OUT NOTEBOOK...``: for every notebook, in the order given, the
executed copy goes to ``OUT/<stem>.ipynb`` and then ``OUT/<stem>.json`` = {"errors": [...], "elapsed": s,
"exception": "..." or null}. The json is written last (atomically), so its presence means the notebook is
done. tests/conftest.py starts this in the background as soon as the notebook tests are collected, so the
notebooks (each its own kernel process) run on the second core while the rest of the suite runs on the
first; tests/test_notebooks.py waits for each result and asserts on it.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from pathlib import Path

import nbformat
from nbclient import NotebookClient

TIMEOUT_S = 600  # per cell


def run(path: Path, out: Path) -> dict:
    t0 = time.monotonic()
    exception, nb = None, nbformat.v4.new_notebook()
    try:
        nb = nbformat.read(path, as_version=4)
        NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                       resources={"metadata": {"path": str(path.parent)}}).execute()
    except Exception as exc:  # a failing cell raises CellExecutionError: recorded, the next notebook still runs
        exception = "".join(traceback.format_exception_only(type(exc), exc))[-4000:]
    errors = [{"cell": i, "ename": o.get("ename"), "evalue": o.get("evalue")}
              for i, c in enumerate(nb.cells) if c.cell_type == "code"
              for o in c.outputs if o.output_type == "error"]
    nbformat.write(nb, out / f"{path.stem}.ipynb")
    return {"errors": errors, "elapsed": time.monotonic() - t0, "exception": exception}


def main(argv: list[str]) -> int:
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for name in argv[1:]:
        path = Path(name)
        status = run(path, out)
        tmp = out / f"{path.stem}.json.part"
        tmp.write_text(json.dumps(status), encoding="utf-8")
        os.replace(tmp, out / f"{path.stem}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
