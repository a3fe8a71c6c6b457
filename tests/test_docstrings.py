"""Docstrings in python-control's spirit over the whole public API: every class, function, method and property
of each package's ``__all__`` and of the plain modules (docs/conf.py ``PUBLIC_OBJECTS``, the same objects the
API pages show) has a docstring; where it has a numpydoc Parameters section, that section names exactly the
signature's parameters (private ``_x`` ones aside), as numpydoc's own validator (``numpydoc.validate``) reads
them; the examples in every flexarm module's docstrings run as doctests.

A one-line docstring without sections is accepted (python-control requires sections; we do not yet).
"""

from __future__ import annotations

import doctest
import importlib
import inspect
import pkgutil
import sys
import warnings
from pathlib import Path

import pytest

numpydoc_validate = pytest.importorskip("numpydoc.validate", reason="numpydoc is in the dev extra")
Validator, get_doc_object, validate = (numpydoc_validate.Validator, numpydoc_validate.get_doc_object,
                                       numpydoc_validate.validate)

sys.path.insert(0, str(Path(__file__).parents[1] / "docs"))
from conf import PUBLIC_OBJECTS  # noqa: E402

import flexarm  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:zmq.eventloop.ioloop is deprecated:DeprecationWarning")

class _WithInherited(Validator):
    """numpydoc's validator on the docstring ``inspect.getdoc`` finds: a method that overrides a documented
    method of a base class (``Law.reset``) inherits its docstring, as the API pages show it."""

    def __init__(self, obj_name):  # numpydoc.validate passes the object as obj_name=
        super().__init__(get_doc_object(obj_name))
        self.raw_doc = inspect.getdoc(self.obj) or ""


def _covered():
    items = []
    for name, obj in PUBLIC_OBJECTS.values():
        if isinstance(obj, (classmethod, staticmethod)):
            obj = obj.__func__
        items.append((name, obj))
    return sorted(items, key=lambda item: item[0])


OBJECTS = _covered()


def problems(obj) -> list[str]:
    """What numpydoc's validator finds wrong with ``obj``'s docstring (GL08 no docstring, the numpydoc parse
    warnings, PR01/PR02 where a Parameters section exists); private ``_x`` parameters need no entry."""
    if isinstance(obj, property):
        return [] if (inspect.getdoc(obj) or "").strip() else ["GL08 no docstring"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = validate(obj, validator_cls=_WithInherited)
        checker = _WithInherited(obj)
    out = [f"numpydoc: {w.message}".split("\n")[0] for w in caught if issubclass(w.category, UserWarning)]
    codes = {code: message for code, message in report["errors"]}
    if "GL08" in codes:
        return [*out, "GL08 no docstring"]
    if checker.doc_all_parameters:
        try:
            signature = checker.signature_parameters
        except (TypeError, ValueError):  # a builtin without a signature: nothing to match
            signature = ()
        documented = list(checker.doc_all_parameters)
        missing = [p for p in signature if p not in documented and not p.lstrip("*").startswith("_")]
        unknown = [d for d in documented if d not in signature]
        if missing:
            out.append(f"PR01 not documented: {missing}")
        if unknown:
            out.append(f"PR02 documented but not in the signature: {unknown}")
    return out


def test_the_covered_api_is_the_whole_public_api():
    names = {name for name, _ in OBJECTS}
    assert len(OBJECTS) > 400
    for package in ("flexarm.sim", "flexarm.analysis", "flexarm.control", "flexarm.observers", "flexarm.identify",
                    "flexarm.scenarios", "flexarm.urdf", "flexarm.viz", "flexarm.flexjoint", "flexarm.trajectories",
                    "flexarm.protocols", "flexarm.signals", "flexarm.validation", "flexarm.dynamics"):
        assert any(n.startswith(package + ".") for n in names), package
    assert "flexarm.simulate" in names and "flexarm.sweep" in names and "flexarm.RigidArm.M" in names


@pytest.mark.parametrize("qual,obj", OBJECTS, ids=[q for q, _ in OBJECTS])
def test_docstring_exists_and_parameters_match_the_signature(qual, obj):
    found = problems(obj)
    assert not found, f"{qual}: {found}"


def _doctest_modules() -> list[str]:
    """Every flexarm module (private ones aside) with an example in a docstring."""
    finder = doctest.DocTestFinder(exclude_empty=True)
    out = []
    for info in pkgutil.walk_packages(flexarm.__path__, "flexarm."):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        mod = importlib.import_module(info.name)
        if any(t.examples for t in finder.find(mod, info.name)):
            out.append(info.name)
    return out


DOCTEST_MODULES = _doctest_modules()


def test_the_examples_are_found():
    for module in ("flexarm.urdf", "flexarm.flexjoint.thesis", "flexarm.protocols", "flexarm.sweep",
                   "flexarm.viz.meshcat_viz", "flexarm.viz.notebook"):
        assert module in DOCTEST_MODULES, module


@pytest.mark.parametrize("module", DOCTEST_MODULES)
def test_docstring_examples_run(module, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # an example that writes a file writes it here
    mod = importlib.import_module(module)
    finder = doctest.DocTestFinder(exclude_empty=True)
    tests = [t for t in finder.find(mod, module) if t.examples]
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {module} failed (output above)"
    assert result.attempted > 0
