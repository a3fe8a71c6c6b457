"""Compiled kernels: build a C++ source of the package against the ``pin`` wheel's Pinocchio and load it.

flexarm's compiled paths (the plant step of :mod:`flexarm.sim`, the sliding observers' integration of
:mod:`flexarm.observers`, ...) are each one C++ source shipped as package data with a plain C ABI
(loaded with ctypes: no pybind11, no Python headers). This module is the one place that builds and
loads them, so every layer can have a compiled kernel without importing a higher one.

How a source is built: on first use it is compiled with the system C++ compiler against the headers
and ``libpinocchio_default`` that the ``pin`` wheel ships (``cmeel.prefix``; Eigen headers from
``cmeel-eigen``) into a per-user cache, ``$FLEXARM_CACHE`` or ``~/.cache/flexarm/native/<key>/<stem>.so``,
the key hashing the source, the flags, the pin version and the platform. The build holds a file lock
and renames the library into place atomically, so concurrent processes compile once and never load a
half-written file. It prints one line on stderr when it starts (what it builds and where it caches),
one when it is done (or failed), and one while it waits for another process's build: always, terminal
or not. When a compiler or headers are missing, or the build fails, :func:`load` warns once per source
and returns None: the caller keeps its Python path. ``FLEXARM_NATIVE=0`` disables every compiled kernel.

No FMA contraction and no ``-march``: a kernel rounds like numpy does for the same operations in the
same order (the plant step is bit-identical to the Python path; see each kernel's tests).

What a build costs, and why the kernels are written as they are (g++ 12, 2 cores): most of a kernel's
compile time is Pinocchio's templates, not its own code. So a kernel (1) receives its Pinocchio model as
flat arrays (:func:`model_arrays`) and rebuilds it with the shared header ``_pinocchio_model.hpp``
instead of ``loadFromString(saveToString())``: boost serialization alone cost ~35 s per kernel; (2) calls
the algorithms with ``Eigen::Ref<const VectorXd>`` arguments where Pinocchio's public template would
otherwise be instantiated for ``VectorXd`` (``aba``, ``crba``): that is the instantiation
``libpinocchio_default`` ships, declared ``extern`` under ``PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION``; (3)
gets the joint torque regressor from the library through the header's declaration (the template is
``inline``, which an ``extern template`` does not keep the compiler from instantiating). The plant step
went from ~185 s to ~27 s, the law kernels from ~245 s to ~37 s (medians of two builds). A second shared
header, ``_pinocchio_split.hpp``, holds Pinocchio's ABA, RNEA and joint torque regressor split at the
configuration (the same statements, instantiated for the eight 1-DOF joint types only; it copies
``bodyRegressor`` instead of including ``pinocchio/algorithm/regressor.hpp``, which alone took a kernel's
build from ~35 s to ~90 s). A third, ``_hinf_steps.hpp``, holds the chapter-6 steps, which the law kernel
runs per sample and the plant step inside its loop (one statement sequence each, the same bits). The
headers a source includes with quotes are part of its cache key
(:func:`local_includes`): editing a shared header rebuilds its kernels.
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

DEFINES = ["-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
           "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
           "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION"]
# No FMA contraction and no -march: the compiled kernels must round exactly like numpy.
FLAGS = ["-O3", "-DNDEBUG", "-shared", "-fPIC", "-std=c++17", "-ffp-contract=off", "-w"]
#: for kernels that spread work over threads; dropped when the compiler lacks it
OPENMP = ["-fopenmp"]

#: every compiled kernel of the package, registered by its bindings module: {source: (abi, what)}
KERNELS: dict[Path, tuple[int, str]] = {}

_loaded: dict[Path, object] = {}   # source -> the loaded CDLL, or False once it is known to be unavailable
_why: dict[Path, str] = {}
_warned: set[Path] = set()


def register(source: Path, *, abi: int, what: str) -> Path:
    """Declare a compiled kernel (called once by its bindings module at import) so that
    :func:`build_all` builds it ahead of use; returns ``source`` as a Path."""
    source = Path(source)
    KERNELS[source] = (int(abi), str(what))
    return source


def build_all(jobs: int = 2, verbose: bool = True) -> list[tuple[str, Path | None, str | None]]:
    """Build every registered kernel that is not cached yet, ``jobs`` compilers at a time (each build says
    on stderr what it builds; a cached one says nothing). Returns (what, library path or None, error or
    None) per kernel, in registration order: a kernel that cannot be built is reported, not raised (its
    callers then run the Python path, with one warning).

    The builds start largest source first (longest-processing-time first, the source's size standing for
    its compile time): started last, the longest build runs alone at the end while the other compiler
    idles (measured on 2 cores: the plant step and the law kernels first, then the observers' 258 s alone,
    329 s in all)."""
    from concurrent.futures import ThreadPoolExecutor

    def one(item):
        source, (abi, what) = item
        try:
            return what, build(source, abi=abi, what=what, verbose=verbose), None
        except Exception as exc:  # reported to the caller
            return what, None, f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"

    def size(source: Path) -> int:
        try:
            return Path(source).stat().st_size
        except OSError:  # a missing source: its build reports it
            return 0

    items = list(KERNELS.items())
    order = sorted(range(len(items)), key=lambda k: -size(items[k][0]))
    with ThreadPoolExecutor(max_workers=max(1, int(jobs))) as pool:  # the compilers are subprocesses
        done = dict(zip(order, pool.map(one, [items[k] for k in order]), strict=True))
    return [done[k] for k in range(len(items))]


def enabled() -> bool:
    """False when ``FLEXARM_NATIVE=0`` (or ``false``/``no``/``off``)."""
    return os.environ.get("FLEXARM_NATIVE", "1").strip().lower() not in ("0", "false", "no", "off")


def prefix() -> Path:
    """The ``cmeel.prefix`` of the installed ``pin`` wheel (its ``include`` and ``lib`` folders)."""
    import pinocchio as pin
    return Path(pin.__file__).resolve().parents[4]  # .../cmeel.prefix/lib/pythonX.Y/site-packages/pinocchio


def cache_dir() -> Path:
    """``$FLEXARM_CACHE/native`` or ``$XDG_CACHE_HOME/flexarm/native`` (default ``~/.cache/flexarm/native``)."""
    root = os.environ.get("FLEXARM_CACHE")
    base = Path(root) if root else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "flexarm"
    return base / "native"


def key(source: Path, abi: int, where: Path | None = None) -> str:
    """The cache key of ``source`` (16 hex digits): its text and the text of the package headers it
    includes (``#include "..."``, see :func:`local_includes`), the flags, pin's version and prefix, the
    platform and the kernel's ABI version."""
    import pinocchio as pin
    where = prefix() if where is None else where
    h = hashlib.sha256(Path(source).read_bytes())
    for header in local_includes(source):  # editing a shared header rebuilds every kernel that includes it
        h.update(f"|{header.name}|".encode())
        h.update(header.read_bytes())
    h.update(" ".join(FLAGS + OPENMP + DEFINES).encode())
    h.update(f"{pin.__version__}|{where}|{platform.machine()}|{sys.platform}|{abi}".encode())
    return h.hexdigest()[:16]


_QUOTED_INCLUDE = re.compile(r'^\s*#\s*include\s*"([^"]+)"', re.MULTILINE)


def local_includes(source: Path) -> list[Path]:
    """The files ``source`` includes with quotes (``#include "../_pinocchio_model.hpp"``), resolved against
    the including file's folder as the compiler does, and theirs in turn, in first-seen order. A quoted
    include that does not exist is an error (the compiler would fail on it later, after the cache key)."""
    seen: list[Path] = []
    todo = [Path(source)]
    while todo:
        current = todo.pop(0)
        for name in _QUOTED_INCLUDE.findall(current.read_text()):
            header = (current.parent / name).resolve()
            if not header.is_file():
                raise RuntimeError(f"{current.name} includes \"{name}\", which is not at {header}")
            if header not in seen:
                seen.append(header)
                todo.append(header)
    return seen


#: the joint types :func:`model_arrays` carries (Pinocchio's ``shortname()``) and their codes in
#: ``_pinocchio_model.hpp`` (``flexarm::JointKind``): every 1-DOF revolute or prismatic joint
JOINT_KINDS = {"JointModelRX": 1, "JointModelRY": 2, "JointModelRZ": 3, "JointModelPX": 4, "JointModelPY": 5,
               "JointModelPZ": 6, "JointModelRevoluteUnaligned": 7, "JointModelPrismaticUnaligned": 8}
#: the version of the arrays' layout (``FLEXARM_MODEL_LAYOUT`` in ``_pinocchio_model.hpp``)
MODEL_LAYOUT = 1


def model_arrays(model) -> tuple[np.ndarray, np.ndarray]:
    """A Pinocchio model as the flat arrays the compiled kernels rebuild it from (``flexarm::build_model``
    in ``_pinocchio_model.hpp``, which documents the layout): the tree, each joint's type and axis, the
    joint placements, body inertias, armature, gravity and frames, copied value by value, so that the
    rebuilt model's rnea/aba/crba/regressor results are bitwise those of ``model``.

    Parameters
    ----------
    model : pinocchio.Model
        The model (not modified).

    Returns
    -------
    ints : ndarray of int64
    reals : ndarray of float64

    Raises
    ------
    ConfigError
        A joint type the kernels do not rebuild (named with the joint): only the 1-DOF revolute and
        prismatic joints of :data:`JOINT_KINDS` are covered (a continuous, spherical, free-flyer, helical,
        mimic or composite joint is not).
    """
    from flexarm.errors import ConfigError

    ints = [MODEL_LAYOUT, model.njoints, model.nframes, model.nv]
    reals = [*model.gravity.linear, *model.gravity.angular, *np.asarray(model.armature, dtype=float)]
    for j in range(1, model.njoints):
        joint = model.joints[j]
        kind = joint.shortname()
        if kind not in JOINT_KINDS:
            raise ConfigError(f"joint {model.names[j]!r} (index {j}) is a {kind}: the compiled kernels rebuild "
                              f"only 1-DOF revolute and prismatic joints ({', '.join(JOINT_KINDS)})")
        axis = joint.extract().axis if kind.endswith("Unaligned") else np.zeros(3)
        ints += [model.parents[j], JOINT_KINDS[kind]]
        placement, inertia = model.jointPlacements[j], model.inertias[j]
        rot = inertia.inertia  # the symmetric 3x3 of the body: its lower triangle, in Symmetric3's order
        reals += [*axis, *placement.rotation.ravel(), *placement.translation, inertia.mass, *inertia.lever,
                  rot[0, 0], rot[1, 0], rot[1, 1], rot[2, 0], rot[2, 1], rot[2, 2]]
    for f in range(1, model.nframes):
        frame = model.frames[f]
        ints += [frame.parentJoint, frame.parentFrame, int(frame.type)]
        reals += [*frame.placement.rotation.ravel(), *frame.placement.translation]
    return np.array(ints, dtype=np.int64), np.array(reals, dtype=np.float64)


def command(source: Path, out: Path, openmp: bool = True, where: Path | None = None) -> list[str]:
    """The compiler call that builds ``source`` into the shared library ``out``."""
    where = prefix() if where is None else where
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
    if cxx is None:
        raise RuntimeError("no C++ compiler found (set CXX or install g++)")
    inc, lib = where / "include", where / "lib"
    for need in (inc / "pinocchio" / "multibody.hpp", inc / "eigen3" / "Eigen" / "Core"):
        if not need.exists():
            raise RuntimeError(f"missing header {need} (the Eigen headers come from `pip install cmeel-eigen`)")
    return [cxx, *FLAGS, *(OPENMP if openmp else []), *DEFINES, f"-I{inc}", f"-I{inc / 'eigen3'}", str(source),
            "-o", str(out), f"-L{lib}", "-lpinocchio_default", f"-Wl,-rpath,{lib}"]


def build(source: Path, *, abi: int, what: str, verbose: bool = True) -> Path:
    """Compile ``source`` (if not cached) and return the path of its shared library; raises on failure.

    Parameters
    ----------
    source : Path
        The C++ file.
    abi : int
        The kernel's ABI version (part of the cache key; the loader checks it against the library's).
    what : str
        What the kernel is, for the progress lines ("plant step", ...).
    verbose : bool
        Print the progress lines on stderr.
    """
    source = Path(source)
    where = prefix()
    target_dir = cache_dir() / key(source, abi, where)
    target = target_dir / f"{source.stem}.so"
    if target.exists():
        return target
    target_dir.mkdir(parents=True, exist_ok=True)
    with open(target_dir / ".lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another process is building the same key: wait for it
            if verbose:
                _say(f"flexarm: another process is compiling the {what} into {target_dir}; waiting for it")
            fcntl.flock(lock, fcntl.LOCK_EX)
        if target.exists():
            return target
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=target_dir)
        os.close(fd)
        try:
            cmd = command(source, Path(tmp), where=where)
            if verbose:  # always, terminal or not (scripts, notebooks, CI logs): a 2 min silence looks like a hang
                _say(f"flexarm: compiling the {what} (once, up to ~2 min: {source.name} with {Path(cmd[0]).name}) "
                     f"into {target}")
            start = time.monotonic()
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:  # a compiler without OpenMP: threaded kernels then run on one thread
                proc = subprocess.run(command(source, Path(tmp), openmp=False, where=where),
                                      capture_output=True, text=True)
            if proc.returncode != 0:
                if verbose:
                    _say(f"flexarm: compiling the {what} failed after {time.monotonic() - start:.0f} s")
                raise RuntimeError(f"compiling {source.name} failed:\n{proc.stderr[-2000:]}")
            os.replace(tmp, target)  # atomic: readers see no library or a whole one
            if verbose:
                _say(f"flexarm: {what} compiled in {time.monotonic() - start:.0f} s, cached in {target_dir}")
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return target


def _say(line: str) -> None:
    """One line on stderr (when there is one: pythonw has none)."""
    if sys.stderr is not None:
        print(line, file=sys.stderr, flush=True)


def load(source: Path, *, abi: int, what: str, declare: Callable[[ctypes.CDLL], None],
         check: Callable[[ctypes.CDLL], bool] = lambda lib: True, stacklevel: int = 3):
    """The loaded library of ``source``, or None (after one RuntimeWarning per source) when it cannot be
    built or loaded, or when ``FLEXARM_NATIVE=0``.

    Parameters
    ----------
    source : Path
        The C++ file (see :func:`build`).
    abi, what
        As for :func:`build`.
    declare : callable
        Sets the ctypes argument and result types of the library's functions.
    check : callable
        Returns False for a stale library (e.g. its ABI version function disagrees).
    """
    source = Path(source)
    if not enabled():
        return None
    lib = _loaded.get(source)
    if lib is None:
        try:
            path = build(source, abi=abi, what=what)
            # OpenMP threads sleep when idle instead of spinning (on a small machine a spinning thread
            # steals the core the Python law runs on); the user's setting wins
            os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
            lib = ctypes.CDLL(str(path))
            declare(lib)
            if not check(lib):
                raise RuntimeError("stale native library (ABI version mismatch)")
            _loaded[source] = lib
        except Exception as exc:  # no compiler, no headers, failed build: the Python path is used
            _loaded[source], _why[source] = False, f"{type(exc).__name__}: {exc}"
            lib = False
    if lib is False:
        if source not in _warned:
            _warned.add(source)
            warnings.warn(f"flexarm: native {what} unavailable, using the Python path ({_why[source]})",
                          RuntimeWarning, stacklevel=stacklevel)
        return None
    return lib


def forget(source: Path) -> None:
    """Drop what is known about ``source`` (loaded library, failure, warning): the next :func:`load`
    tries again. For tests that change the environment the build sees."""
    source = Path(source)
    _loaded.pop(source, None)
    _why.pop(source, None)
    _warned.discard(source)
