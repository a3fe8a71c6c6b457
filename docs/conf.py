"""Sphinx configuration of the flexarm documentation (``make docs``; offline: no network at build or view time).

* API reference: autosummary pages generated from the numpydoc docstrings for every name in each public
  package's ``__all__`` (templates in ``_templates/autosummary``).
* Markdown pages (MyST): the written guides, and docs/architecture.md, docs/reliability.md,
  docs/identification.md as they are.
* Math: MathJax 3 bundled by the ``sphinx-mathjax-offline`` package (copied into ``_static/mathjax``); the
  pages load it from there, never from a CDN.
* Notebooks (MyST-NB, never executed by Sphinx): ``_copy_notebooks`` puts every notebook of notebooks/ into
  docs/nb/ (generated, git-ignored) before the sources are read: the executed copy from the folder
  ``FLEXARM_EXECUTED_NOTEBOOKS`` names when it is set (``make docs`` executes them first with
  tests/_notebook_runner.py, the runner of the test suite; a notebook missing there, or one whose run
  recorded an error, is a warning, i.e. an error with -W), else the notebook as kept in git, without outputs
  (the test build).
* intersphinx is off by default (it needs the inventories of numpy/scipy/pinocchio from the network);
  ``FLEXARM_DOCS_INTERSPHINX=1`` turns it on for a build that has the network.
* Nitpicky: every cross-reference must resolve (with -W a dangling one fails the build). numpydoc links the
  parameter types that name a flexarm class; the words of Python's and NumPy's types stay plain text (no
  inventory offline). A reference written relative to its docstring's module, or to the module that
  defines a re-exported object, is resolved by ``_resolve_elsewhere``; every other module of flexarm has a
  target on the generated page api/modules (``_write_source_modules``), with the helpers and constants its
  docstrings refer to. ``nitpick_ignore`` holds the few that cannot resolve, each with its reason.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import sys
import types
from pathlib import Path

import flexarm

sys.path.insert(0, str(Path(__file__).parent))

project = "flexarm"
author = "the flexarm authors"
copyright = "the flexarm authors, BSD-3-Clause"
version = release = flexarm.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",  # MyST Markdown pages (it loads myst_parser) and the notebooks
    "sphinx-mathjax-offline",
]
if os.environ.get("FLEXARM_DOCS_INTERSPHINX"):
    extensions.append("sphinx.ext.intersphinx")
    intersphinx_mapping = {
        "python": ("https://docs.python.org/3", None),
        "numpy": ("https://numpy.org/doc/stable", None),
        "scipy": ("https://docs.scipy.org/doc/scipy", None),
    }

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
templates_path = ["_templates"]
exclude_patterns = ["_build", "_executed", "**.ipynb_checkpoints"]  # _executed: make docs's executed copies (rendered from nb/)
root_doc = "index"
nitpicky = True  # every cross-reference must resolve (-W makes a dangling one an error)
#: References that cannot resolve offline: the standard library's classes that appear as bases in a
#: ``Bases:`` line (there is no Python inventory without the network; see intersphinx below).
nitpick_ignore = [("py:class", "abc.ABC"), ("py:class", "collections.abc.Mapping")]
#: Known dangling references in docstrings of flexarm.sim, analysis, control, observers and identify (edited
#: by their engineers while this list was written): each names a private or undocumented object. Fix the
#: docstring there, then delete the entry here; the list only shrinks.
nitpick_ignore += [
    ("py:func", "flexarm.flexjoint.modes.linearized_matrices"),  # sim.sizing.linearised_stack: the module
    # flexarm.flexjoint.modes is shadowed by the function flexarm.flexjoint.modes (no module page)
    ("py:func", "_ideal_signals"),  # sim.runner.ideal_a2 (as committed): a private function
]

autosummary_generate = True
#: The packages of api.rst (each has its own page): a package page links them instead of generating them.
API_PACKAGES = ["flexarm", "flexarm.analysis", "flexarm.control", "flexarm.flexjoint", "flexarm.identify",
                "flexarm.observers", "flexarm.scenarios", "flexarm.sim", "flexarm.trajectories", "flexarm.urdf",
                "flexarm.viz"]

def _module_members() -> dict[str, list[str]]:
    import importlib
    import types

    out = {}
    for name in API_PACKAGES:
        pkg = importlib.import_module(name)
        out[name] = [m for m in pkg.__all__ if isinstance(getattr(pkg, m), types.ModuleType)]
    return out


#: Modules without an __all__, documented with their members on api_modules.rst.
PLAIN_MODULES = ["flexarm.protocols", "flexarm.signals", "flexarm.validation", "flexarm.sweep", "flexarm.dynamics"]

#: Names in a package's __all__ that are modules (the templates cannot tell a module from a constant).
autosummary_context = {"api_packages": API_PACKAGES, "module_members": _module_members()}
autosummary_ignore_module_all = False  # a package's page lists exactly its __all__
autosummary_imported_members = True
autodoc_typehints = "none"  # the numpydoc sections say the types
numpydoc_show_class_members = False  # autosummary's class template lists them
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()

nb_execution_mode = "off"  # the notebooks are executed before the build, by the suite's runner, or not at all
nb_merge_streams = True
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]

html_theme = "pydata_sphinx_theme"
html_title = f"flexarm {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "use_edit_page_button": False,
}
html_static_path: list[str] = []
html_show_sourcelink = False


# -- docstring text that docutils would misread -------------------------------------------------------
# The docstrings write norms and absolute values as |x| (plain text in the source); reStructuredText reads
# |x| as a substitution. Outside inline literals and table rules, a bar is escaped before numpydoc parses.
_LITERAL = re.compile(r"(``.*?``)")


_TABLE_RULE = re.compile(r"^\s*=+( +=+)+\s*$")


def _escape_bars(line: str, in_table: bool) -> str:
    stripped = line.strip()
    if "|" not in line or stripped.startswith("+") or (stripped.startswith("|") and stripped.endswith("|")):
        return line  # no bar, or a grid-table row
    bar = "\u2223" if in_table else r"\|"  # in a simple table an escape would shift the columns: a look-alike
    return "".join(part if part.startswith("``") else part.replace("|", bar) for part in _LITERAL.split(line))


_ANNOTATED_SECTION = re.compile(r"^(\s*)(Parameters|Returns|Attributes|Other Parameters) \((.+)\)\s*$")


def _plain_text_fixes(app, what, name, obj, options, lines) -> None:
    # "Parameters (besides those of X)" over dashes: numpydoc knows no such section; the remark goes first
    for i in range(len(lines) - 1):
        m = _ANNOTATED_SECTION.match(lines[i])
        if m and set(lines[i + 1].strip()) == {"-"}:
            lines[i: i + 2] = [f"{m[1]}{m[2]}: {m[3]}.", "", m[1] + m[2], m[1] + "-" * len(m[2])]
            break
    in_table = False
    for i, line in enumerate(lines):
        if _TABLE_RULE.match(line):
            in_table = True
        elif not line.strip():
            in_table = False
        lines[i] = _escape_bars(line, in_table)
        # a section heading longer than its dashes ("Parameters (besides those of X)" over "----------")
        if i and set(line.strip()) == {"-"} and len(line.strip()) >= 3 and lines[i - 1].strip():
            head = lines[i - 1]
            if len(head.strip()) > len(line.strip()):
                lines[i] = line[: len(line) - len(line.lstrip())] + "-" * len(head.strip())


def _quiet_canonical_alias(app) -> None:
    """A re-exported class (flexarm.Result and flexarm.sim.Result) has one page per public name; both
    register the same canonical alias (flexarm.sim.result.Result). Keep the first alias, silently: the
    real duplicates (two descriptions of one public name) still warn."""
    from sphinx.domains.python import PythonDomain

    note = PythonDomain.note_object
    if getattr(note, "_flexarm", False):
        return

    def note_object(self, name, objtype, node_id, aliased=False, location=None):
        other = self.objects.get(name)
        if aliased and other is not None and other.aliased:
            return None
        return note(self, name, objtype, node_id, aliased=aliased, location=location)

    note_object._flexarm = True
    PythonDomain.note_object = note_object


# -- cross-references (nitpicky: every reference must resolve) -----------------------------------------
_MISSING = object()


def _load(dotted: str):
    """The object a dotted name names: the longest importable module, then attributes (a class attribute from
    the class ``__dict__``: the property or function, not its value); None if there is none."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except Exception:  # not a module name (or not importable): a shorter prefix
            continue
        for attr in parts[i:]:
            obj = vars(obj).get(attr, _MISSING) if inspect.isclass(obj) else getattr(obj, attr, _MISSING)
            if obj is _MISSING:
                return None
        return obj
    return None


def _public_names() -> dict[int, tuple[str, object]]:
    """{id(object): (its public name, the object)} for every class and function (and their methods and
    properties) of each package's __all__ and of the plain modules; the shortest name wins
    (flexarm.RigidArm over flexarm.dynamics.RigidArm)."""
    found: dict[int, tuple[str, object]] = {}

    def note(name, obj):
        if id(obj) not in found or len(name) < len(found[id(obj)][0]):
            found[id(obj)] = (name, obj)  # the object is kept alive with its name: ids stay unique

    def members(mod, names):
        for attr in names:
            obj = getattr(mod, attr, None)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            note(f"{mod.__name__}.{attr}", obj)
            if inspect.isclass(obj):
                for key, member in vars(obj).items():
                    if not key.startswith("_") and isinstance(member, (property, classmethod, staticmethod,
                                                                         types.FunctionType)):
                        note(f"{mod.__name__}.{attr}.{key}", member)

    for name in API_PACKAGES + PLAIN_MODULES:
        mod = importlib.import_module(name)
        names = list(getattr(mod, "__all__", [])) if name in API_PACKAGES else [
            k for k, v in vars(mod).items() if not k.startswith("_") and getattr(v, "__module__", None) == name]
        for attr in names:
            sub = getattr(mod, attr, None)
            if isinstance(sub, types.ModuleType):  # a module member (flexarm.flexjoint.thesis): its own names
                members(sub, [k for k, v in vars(sub).items()
                              if not k.startswith("_") and getattr(v, "__module__", None) == sub.__name__])
        members(mod, names)
    return found


PUBLIC_OBJECTS = _public_names()
#: {id(object): public name} of every public class, function, method and property.
PUBLIC = {key: name for key, (name, _) in PUBLIC_OBJECTS.items()}


def _class_aliases() -> dict[str, str]:
    """numpydoc parameter types: a class's short name links to its page (``FlexibleJointArm``), unless two
    different public classes share it (``Estimate``: flexarm.signals and flexarm.identify); numpydoc's own
    links into Python and NumPy (``float``, ``ndarray``) stay plain text, the build has no inventory of
    theirs (offline)."""
    from numpydoc.xref import DEFAULT_LINKS

    by_short: dict[str, set[int]] = {}
    names: dict[str, str] = {}
    for key, (name, obj) in PUBLIC_OBJECTS.items():
        if inspect.isclass(obj):
            short = name.rsplit(".", 1)[1]
            by_short.setdefault(short, set()).add(key)
            names.setdefault(short, name)
    out = {word: word for word in DEFAULT_LINKS}  # plain text (a word aliased to itself is not wrapped)
    out.update({short: names[short] for short, keys in by_short.items() if len(keys) == 1})
    return out


numpydoc_xref_param_type = True
numpydoc_xref_ignore = "all"  # only the aliases link: the other words of a type ("(n,)", "array_like") do not
numpydoc_xref_aliases = _class_aliases()


def _source_modules() -> list[str]:
    """The non-private modules of flexarm without a page of their own (flexarm.control.tracking, ...)."""
    import pkgutil

    own = set(API_PACKAGES) | set(PLAIN_MODULES) | {f"{p}.{m}" for p, ms in _module_members().items() for m in ms}
    return [m.name for m in pkgutil.walk_packages(flexarm.__path__, "flexarm.")
            if m.name not in own and not any(part.startswith("_") for part in m.name.split("."))]


#: Helpers whose docstring does not render yet (owned by the engineers of those modules: fix it there).
HELPERS_LEFT_OUT = {
    "flexarm.control.defaults.JointDesign",  # "flexible_" reads as a reST link target without a target
}


def _helpers(module: str) -> list[str]:
    """The names a module defines at its top level (functions, classes, constants; by its source) that are
    not public elsewhere: documented on the source-modules page, so that the docstrings' references to
    them (:func:`flexarm.control.defaults.joint_design`, :data:`GAMMA_FACTOR`) resolve."""
    import ast

    try:
        mod = importlib.import_module(module)
        tree = ast.parse(Path(mod.__file__).read_text(encoding="utf-8"))
    except Exception:  # a module that does not import here: no helpers
        return []
    names = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.append(node.name)
        elif isinstance(node, ast.Assign):
            names += [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.append(node.target.id)
    package = importlib.import_module(module.rsplit(".", 1)[0])
    exported = set(getattr(package, "__all__", ()))  # a public constant (SQUARE_CORNERS) has its page
    return [n for n in dict.fromkeys(names) if not n.startswith("_") and n in vars(mod) and n not in exported
            and f"{module}.{n}" not in HELPERS_LEFT_OUT
            and id(vars(mod)[n]) not in PUBLIC and not isinstance(vars(mod)[n], types.ModuleType)]


def _write_source_modules(app) -> None:
    """docs/api/modules.rst (generated, like the autosummary stubs): one target per module that has no page
    of its own, with its summary and the public names it defines, so that :mod:`flexarm.control.tracking`
    (the errata table, the package docstrings) resolves to something a reader can use."""
    defined: dict[str, list[str]] = {}
    for name in PUBLIC.values():
        if inspect.isclass(_load(name.rsplit(".", 1)[0])):
            continue  # methods and properties: their class is listed
        obj = _load(name)
        module = getattr(obj, "__module__", None)
        if module:
            defined.setdefault(module, []).append(name)
    shadowed = set(PUBLIC.values())
    lines = ["Source modules", "==============", "",
             "The modules behind the packages' public names, with the names each one defines (their pages are "
             "the package pages). Private modules (``_name``) are not listed.", ""]
    for module in _source_modules():
        try:
            doc = inspect.getdoc(importlib.import_module(module)) or ""
        except Exception:  # a module that does not import here still gets its target
            doc = ""
        summary = " ".join(doc.split("\n\n", 1)[0].split("\n")).strip()
        lines += [module, "-" * len(module), "", f".. py:module:: {module}"]
        if module in shadowed:  # flexarm.flexjoint.modes is also the function of that name: it keeps the target
            lines.append("   :no-index:")
        lines.append("")
        if summary:
            lines += [summary, ""]
        names = sorted(defined.get(module, []))
        if names:
            lines += ["Defines: " + ", ".join(f":obj:`~{n}`" for n in names) + ".", ""]
        # the command line and the named experiments are documented by their --help and scenarios.names()
        helpers = [] if module.endswith(".cli") or module.startswith("flexarm.scenarios.") else _helpers(module)
        if helpers and module not in shadowed:
            lines += ["Its other names (the helpers and constants the docstrings refer to):", "",
                      f".. currentmodule:: {module}", ""]
            for helper in helpers:
                obj = vars(importlib.import_module(module))[helper]
                kind = "class" if inspect.isclass(obj) else "function" if callable(obj) else "data"
                lines += [f".. auto{kind}:: {helper}"] + (["   :members:"] if kind == "class" else []) + [""]
            lines += [".. currentmodule:: None", ""]
    out = Path(app.srcdir) / "api" / "modules.rst"
    out.parent.mkdir(exist_ok=True)
    text = "\n".join(lines)
    if not out.is_file() or out.read_text(encoding="utf-8") != text:  # unchanged: not re-read
        out.write_text(text, encoding="utf-8")


def _prefixes(module: str | None) -> list[str]:
    parts = (module or "").split(".") if module else []
    return [".".join(parts[:i]) for i in range(len(parts), 0, -1)]


def _resolve_elsewhere(app, env, node, contnode):
    """A Python reference Sphinx did not find, resolved the way its author meant it:

    * relative to the enclosing modules and to the module that defines the documented object
      (:mod:`stability` in flexarm.analysis, :func:`tip_frame` on the page of flexarm.RigidArm);
    * through the object it names: a name in the defining module (``flexarm.identify.experiment.truth``)
      resolves to the public name of the same object (``flexarm.identify.truth``).

    What resolves neither way still warns (nitpicky)."""
    if node.get("refdomain") != "py":
        return None
    domain = env.get_domain("py")
    target, module, cls = node["reftarget"], node.get("py:module"), node.get("py:class")
    scopes = _prefixes(module)
    context = _load(f"{module}.{cls}" if cls else module) if module else None
    home = getattr(context, "__module__", None) if inspect.isclass(context) else None
    candidates = [target]
    if cls:
        candidates += [f"{module}.{cls}.{target}", f"{home}.{cls.split('.')[-1]}.{target}" if home else None]
    # a docstring's node knows its object ("...:docstring of flexarm.sweep.sweep"): its module and class
    documented = re.search(r"docstring of (\S+)$", node.source or "")
    owner = _load(documented[1]) if documented else None
    owner_module = getattr(owner, "__module__", None)
    qualname = getattr(owner, "__qualname__", "")
    if owner_module and "." in qualname:
        candidates.append(f"{owner_module}.{qualname.rsplit('.', 1)[0]}.{target}")
    candidates += [f"{p}.{target}" for p in scopes + _prefixes(home) + _prefixes(owner_module)]
    head, _, rest = target.partition(".")
    if rest and numpydoc_xref_aliases.get(head, head) != head:  # PhysicalBox.parameters: a public class's
        candidates.append(f"{numpydoc_xref_aliases[head]}.{rest}")  # unique short name, then the member
    for candidate in filter(None, candidates):
        name = candidate if candidate in domain.objects else None
        if name is None:
            obj = _load(candidate)
            name = PUBLIC.get(id(obj)) if obj is not None else None
        if name and name in domain.objects:
            new = node.deepcopy()
            new["reftarget"], new["refspecific"] = name, False
            return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], name, new, contnode)
    return None


def _public_bases(app, name, obj, options, bases) -> None:
    """``Bases:`` lists public classes only: a private or unlisted flexarm base (control._common.LinkMotorLaw,
    flexjoint.model.JointPlant) is replaced by its own bases, up to public ones."""
    out = []

    def walk(base):
        if base is object:
            return
        if not base.__module__.startswith("flexarm") or id(base) in PUBLIC:
            if base not in out:
                out.append(base)
            return
        for parent in base.__bases__:
            walk(parent)

    for base in list(bases):
        walk(base)
    bases[:] = out


NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def _copy_notebooks(app) -> None:
    """docs/nb/<name>.ipynb for every notebook of notebooks/: the executed copy of
    ``$FLEXARM_EXECUTED_NOTEBOOKS/<name>.ipynb`` when that folder is given (its ``<name>.json`` status, as
    tests/_notebook_runner.py writes it, must record no error), else the notebook as kept in git."""
    import json
    import shutil

    from sphinx.util import logging

    log = logging.getLogger("flexarm.docs")
    executed = os.environ.get("FLEXARM_EXECUTED_NOTEBOOKS")
    out = Path(app.srcdir) / "nb"
    out.mkdir(exist_ok=True)
    for nb in sorted(NOTEBOOKS.glob("*.ipynb")):
        source = nb
        if executed:
            copy, status = Path(executed) / nb.name, Path(executed) / f"{nb.stem}.json"
            if not copy.is_file() or not status.is_file():
                log.warning(f"notebook {nb.name}: no executed copy in {executed}; rendered without outputs")
            else:
                run = json.loads(status.read_text(encoding="utf-8"))
                if run.get("errors") or run.get("exception"):
                    log.warning(f"notebook {nb.name}: its execution failed ({run.get('errors') or run['exception']})")
                source = copy
        target = out / nb.name
        if not target.is_file() or target.read_bytes() != source.read_bytes():  # unchanged: not re-read
            shutil.copyfile(source, target)


def setup(app):
    app.connect("builder-inited", _copy_notebooks)
    app.connect("autodoc-process-docstring", _plain_text_fixes, priority=100)  # before numpydoc (500)
    app.connect("autodoc-process-bases", _public_bases)
    app.connect("builder-inited", _quiet_canonical_alias)
    app.connect("builder-inited", _write_source_modules)
    app.connect("missing-reference", _resolve_elsewhere)
