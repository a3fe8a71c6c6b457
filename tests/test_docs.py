"""The Sphinx site builds offline with zero warnings (``-W``, nitpicky: every cross-reference resolves), and
holds an API page for every name in each public package's ``__all__``, the written guides, and
docs/architecture.md, reliability.md, identification.md.

One build (about a minute of CPU), into a temporary folder, run in the background while the suite runs
(tests/conftest.py); the notebooks are rendered as kept in git, without outputs (``make docs`` renders the
executed copies: docs/conf.py). Skipped when the docs extra is not installed (``pip install -e ".[docs]"``)."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

for _mod in ("sphinx", "numpydoc", "myst_parser", "myst_nb", "pydata_sphinx_theme"):
    pytest.importorskip(_mod, reason='the docs extra is not installed (pip install -e ".[docs]")')

DOCS = Path(__file__).parents[1] / "docs"
sys.path.insert(0, str(DOCS))
import conf  # noqa: E402
from conf import API_PACKAGES  # noqa: E402

BUDGET_S = 600
GUIDES = ["getting-started", "own-robot", "own-law", "sensors", "sampled-data", "sweeps", "identification",
          "notebooks", "architecture", "errata", "reliability", "api", "api_modules"]


@pytest.fixture(scope="module")
def site(tmp_path_factory, background):
    """The built site: the session's background build (tests/conftest.py) when there is one, else built here."""
    from conftest import docs_command

    job = background.get("docs")
    if job is None:
        out = tmp_path_factory.mktemp("docs")
        t0 = time.monotonic()
        proc = subprocess.run(docs_command(out / "html"), capture_output=True, text=True, timeout=BUDGET_S)
        returncode, text, elapsed = proc.returncode, proc.stdout + proc.stderr, time.monotonic() - t0
        html = out / "html"
    else:
        assert job.wait(BUDGET_S), f"the background docs build did not finish within {BUDGET_S} s"
        returncode, text, elapsed, html = job.returncode, job.output(), job.elapsed, job.out / "html"
    assert returncode == 0, text[-6000:]
    assert "WARNING" not in text and "ERROR" not in text, text[-5000:]
    print(f"\ndocs built in {elapsed:.0f} s")
    return html


def test_an_api_page_for_every_public_name(site):
    missing, pages = [], 0
    for pkg_name in API_PACKAGES:
        pkg = importlib.import_module(pkg_name)
        page = site / "api" / f"{pkg_name}.html"
        assert page.is_file(), page
        for name in pkg.__all__:
            if name.startswith("__"):
                continue  # __version__: in every page's title
            target = site / "api" / f"{pkg_name}.{name}.html"
            if not target.is_file():
                missing.append(f"{pkg_name}.{name}")
                continue
            pages += 1
            text = target.read_text(encoding="utf-8")
            assert f'id="{pkg_name}.{name}"' in text or f'id="module-{pkg_name}.{name}"' in text, target
    assert not missing, missing
    assert pages > 140
    assert importlib.import_module("flexarm").__version__ in (site / "index.html").read_text(encoding="utf-8")


def test_references_are_checked_and_resolve_to_real_pages(site):
    assert conf.nitpicky  # -W then fails the build on any dangling reference
    # a class page documents its methods and properties, a plain module its members
    cls = (site / "api" / "flexarm.RigidArm.html").read_text(encoding="utf-8")
    assert 'id="flexarm.RigidArm.M"' in cls and 'id="flexarm.RigidArm.ee_frame_id"' in cls
    plain = (site / "api_modules.html").read_text(encoding="utf-8")
    assert 'id="flexarm.protocols.StateObserver"' in plain and 'id="flexarm.dynamics.tip_frame"' in plain
    import flexarm.sweep as sweep_module  # listed one by one there (the module is not indexed)

    for name, obj in vars(sweep_module).items():
        if callable(obj) and getattr(obj, "__module__", None) == "flexarm.sweep" and not name.startswith("_"):
            assert name == "sweep" or f'id="flexarm.sweep.{name}"' in plain, name
    # the source modules: a target per module, with the helpers the docstrings refer to
    modules = (site / "api" / "modules.html").read_text(encoding="utf-8")
    for module in ("flexarm.control.tracking", "flexarm.sim.sizing", "flexarm.flexjoint.drives"):
        assert f'id="module-{module}"' in modules, module
    assert 'id="flexarm.control.defaults.joint_design"' in modules
    errata = (site / "errata.html").read_text(encoding="utf-8")
    assert 'href="api/modules.html#module-flexarm.control.tracking"' in errata


def test_numpydoc_sections_are_rendered(site):
    text = (site / "api" / "flexarm.analysis.checked_law.html").read_text(encoding="utf-8")
    assert "Parameters" in text and "Returns" in text and "Raises" in text
    assert "sample_time" in text and "PreRunReport" in text


def test_written_pages_and_included_sources(site):
    for name in GUIDES:
        assert (site / f"{name}.html").is_file(), name
    text = {n: (site / f"{n}.html").read_text(encoding="utf-8") for n in ("reliability", "architecture", "errata",
                                                                          "sweeps", "identification")}
    assert "Untrusted URDF input" in text["reliability"]
    assert "Data flow of one sample" in text["architecture"]
    assert "flexarm.identify" in text["identification"]
    assert "--scheduler" in text["sweeps"] and "dask worker" in text["sweeps"]
    rows = re.findall(r"<tr[^>]*>", text["errata"])
    assert len(rows) > 20  # one row per departure from the print (and the header)
    for eq in ("(3.3.3)", "(5.4.8)", "(5.4.14)", "(5.5.6)", "(6.4.7)"):
        assert eq in text["errata"], eq


def test_the_site_loads_nothing_from_the_network(site):
    remote = re.compile(r"""<(?:script|link)[^>]+(?:src|href)=["']https?://""")
    offenders = [p.name for p in site.rglob("*.html") if remote.search(p.read_text(encoding="utf-8"))]
    assert not offenders, offenders
    assert (site / "_static" / "mathjax" / "tex-chtml.js").is_file()  # bundled MathJax


def test_every_notebook_has_a_page(site):
    """The notebooks are rendered (MyST-NB, not executed by Sphinx): this build has the git copies, their
    markdown and code cells, no outputs."""
    for nb in sorted(conf.NOTEBOOKS.glob("*.ipynb")):
        page = site / "nb" / f"{nb.stem}.html"
        assert page.is_file(), page
        assert "cell_input" in page.read_text(encoding="utf-8"), page
    text = (site / "nb" / "ch2_model.html").read_text(encoding="utf-8")
    assert "Rigid limit" in text and "solve_ivp" in text


class _App:
    def __init__(self, srcdir):
        self.srcdir = str(srcdir)


def test_executed_copies_are_rendered_and_a_failed_run_is_a_warning(tmp_path, monkeypatch, caplog):
    """_copy_notebooks takes the executed copy when FLEXARM_EXECUTED_NOTEBOOKS holds one (what ``make docs``
    renders), warns for a notebook without one or whose run recorded an error."""
    import json
    import logging

    executed = tmp_path / "executed"
    executed.mkdir()
    notebooks = sorted(conf.NOTEBOOKS.glob("*.ipynb"))
    first, second = notebooks[0], notebooks[1]
    (executed / first.name).write_text('{"marker": "executed copy"}', encoding="utf-8")
    (executed / f"{first.stem}.json").write_text(json.dumps({"errors": [], "exception": None}), encoding="utf-8")
    (executed / second.name).write_text("{}", encoding="utf-8")
    (executed / f"{second.stem}.json").write_text(json.dumps({"errors": [{"cell": 3}], "exception": "boom"}),
                                                 encoding="utf-8")
    monkeypatch.setenv("FLEXARM_EXECUTED_NOTEBOOKS", str(executed))
    with caplog.at_level(logging.WARNING):
        conf._copy_notebooks(_App(tmp_path))
    assert (tmp_path / "nb" / first.name).read_text(encoding="utf-8") == '{"marker": "executed copy"}'
    warned = " ".join(r.getMessage() for r in caplog.records)
    assert f"notebook {second.name}: its execution failed" in warned
    assert f"notebook {notebooks[2].name}: no executed copy" in warned
    assert (tmp_path / "nb" / notebooks[2].name).read_bytes() == notebooks[2].read_bytes()  # the git copy
