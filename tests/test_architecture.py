"""The layer rules of docs/architecture.md, checked on the source: every import of every module of
src/flexarm (module level and inside functions: a lazy import is an import) parsed with ast."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "flexarm"


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, int]]:
    """(imported module, line) of every import statement in the file, relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((module, node.lineno))
            # ``from flexarm import sim`` imports the subpackage flexarm.sim
            out += [(f"{module}.{alias.name}", node.lineno) for alias in node.names]
    return out


MODULES = sorted(SRC.rglob("*.py"))
IMPORTS = {_module_name(p): _imports(p) for p in MODULES}


def _violations(importer_prefix: str, forbidden: tuple[str, ...]) -> list[str]:
    bad = []
    for mod, imports in IMPORTS.items():
        if mod != importer_prefix and not mod.startswith(importer_prefix + "."):
            continue
        for name, line in imports:
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                bad.append(f"{mod}:{line} imports {name}")
    return bad


def test_the_parser_sees_lazy_and_relative_imports(tmp_path, monkeypatch):
    """The checker itself: an import inside a function and a relative import are found."""
    pkg = tmp_path / "flexarm" / "control"
    pkg.mkdir(parents=True)
    (pkg / "fake.py").write_text("def f():\n    from ..sim import loop\n    import pinocchio as pin\n")
    monkeypatch.setitem(globals(), "SRC", tmp_path / "flexarm")
    found = _imports(pkg / "fake.py")
    assert ("flexarm.sim", 2) in found and ("flexarm.sim.loop", 2) in found and ("pinocchio", 3) in found
    assert any(name == "pinocchio" for name, _ in IMPORTS["flexarm.dynamics"])
    assert len(MODULES) > 40


@pytest.mark.parametrize(("layer", "forbidden"), [
    ("flexarm.control", ("flexarm.sim", "flexarm.analysis", "flexarm.scenarios", "flexarm.cli", "flexarm.sweep")),
    ("flexarm.observers", ("flexarm.sim", "flexarm.analysis", "flexarm.control", "flexarm.scenarios", "flexarm.cli")),
    ("flexarm.sim", ("flexarm.control", "flexarm.observers", "flexarm.analysis", "flexarm.scenarios", "flexarm.cli")),
    ("flexarm.flexjoint", ("flexarm.control", "flexarm.observers", "flexarm.sim", "flexarm.analysis",
                           "flexarm.scenarios", "flexarm.cli")),
    ("flexarm.dynamics", ("flexarm.flexjoint", "flexarm.control", "flexarm.observers", "flexarm.sim",
                          "flexarm.analysis", "flexarm.scenarios")),
    ("flexarm.urdf", ("flexarm.flexjoint", "flexarm.control", "flexarm.observers", "flexarm.sim",
                      "flexarm.analysis", "flexarm.scenarios")),
    ("flexarm.signals", ("flexarm.flexjoint", "flexarm.control", "flexarm.observers", "flexarm.sim",
                         "flexarm.analysis", "flexarm.scenarios", "flexarm.dynamics", "flexarm.protocols")),
    ("flexarm.protocols", ("flexarm.flexjoint", "flexarm.control", "flexarm.observers", "flexarm.sim",
                           "flexarm.analysis", "flexarm.scenarios", "flexarm.dynamics")),
    ("flexarm.analysis", ("flexarm.scenarios", "flexarm.cli", "flexarm.sweep")),
])
def test_lower_layers_never_import_higher_ones(layer, forbidden):
    assert _violations(layer, forbidden) == []


#: The modules allowed to call Pinocchio: the URDF reader, the rigid layer, the viewer and the compiled step.
PINOCCHIO_OK = ("flexarm.urdf", "flexarm.dynamics", "flexarm.viz", "flexarm.sim._native", "flexarm.native")


def test_only_the_rigid_layer_imports_pinocchio():
    bad = []
    for mod, imports in IMPORTS.items():
        if any(mod == ok or mod.startswith(ok + ".") for ok in PINOCCHIO_OK):
            continue
        bad += [f"{mod}:{line} imports {name}" for name, line in imports
                if name == "pinocchio" or name.startswith("pinocchio.")]
    assert bad == []


# ----------------------------------------------------------------------------- shared validation (flexarm.validation)
def test_one_sample_time_check_and_one_per_joint_check():
    import flexarm.control._common as common
    import flexarm.flexjoint.model as model
    import flexarm.sim.loop as loop
    import flexarm.validation as validation

    assert common.check_sample_time is loop.check_sample_time is validation.check_sample_time
    assert model.per_joint is common.per_joint is validation.per_joint
    for bad in (True, 0.0, -1e-3, float("nan"), float("inf"), 1e-3 + 0j, "0.002", None):
        with pytest.raises(validation.ConfigError, match=r"sample_time must be a finite number > 0 \[s\], got"):
            validation.check_sample_time(bad)
    assert validation.check_sample_time(2) == 2.0 and type(validation.check_sample_time(2)) is float
    with pytest.raises(validation.ConfigError, match=r"kp of joint 'b' is -1.0; it must be finite and > 0"):
        validation.per_joint([1.0, -1.0], 2, "kp", ("a", "b"), positive=True)


def test_check_choice_names_the_field_the_value_and_the_choices():
    from flexarm.validation import ConfigError, check_choice

    assert check_choice("derivatives", "digital", ("digital", "analytic")) == "digital"
    with pytest.raises(ConfigError, match=r"derivatives must be one of \('digital', 'analytic'\), got 'exact'"):
        check_choice("derivatives", "exact", ("digital", "analytic"))
    with pytest.raises(ConfigError, match=r"method must be one of"):
        check_choice("method", ["rk4"], {"rk4"})  # unhashable


def test_an_unknown_scenario_is_an_unknown_name_not_an_unknown_robot():
    import flexarm.scenarios as sc
    from flexarm.errors import UnknownNameError, UnknownRobotError

    with pytest.raises(UnknownNameError, match=r"unknown scenario 'ch5.r2_exakt'; did you mean .*'ch5.r2_exact'") \
            as info:
        sc.get("ch5.r2_exakt")
    assert not isinstance(info.value, UnknownRobotError) and isinstance(info.value, LookupError)
    assert issubclass(UnknownRobotError, UnknownNameError)


# ----------------------------------------------------------------------------- docs/architecture.md runs
def _doc_examples() -> list[str]:
    import re

    text = (SRC.parents[1] / "docs" / "architecture.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_the_architecture_page_has_both_examples():
    blocks = _doc_examples()
    assert len(blocks) == 2
    assert "class MotorPD(Law)" in blocks[0] and "observer=AlphaBeta(T)" in blocks[1]
    assert all(len(b.splitlines()) < 60 for b in blocks)


@pytest.mark.parametrize("index", [0, 1], ids=["user law", "user observer"])
def test_the_architecture_examples_run(index, capsys):
    """Each example asserts its own numbers (link error < 5°, velocity estimate within 0.1 rad/s)."""
    exec(compile(_doc_examples()[index], f"docs/architecture.md[{index}]", "exec"), {"__name__": "__doc_example__"})
    assert "max link" in capsys.readouterr().out
