"""Optional compiled plant step (RK4 over Pinocchio's ABA in C++) for the plain flexible-joint case.

The Python path (:meth:`FlexibleJointArm.vector_field` + :func:`flexarm.sim.loop.rk4`) stays the
reference; the compiled step does the same arithmetic in the same order and gives bitwise-identical
states (tested in ``tests/test_native.py``).

How it is built and shipped: ``_plant.cpp`` is package data, compiled on first use against the ``pin``
wheel's Pinocchio into a per-user cache by :mod:`flexarm.native` (which says on stderr what it builds and
where, and warns once and leaves the Python path in place when it cannot). ``FLEXARM_NATIVE=0``
disables the compiled step.

Substep counts cross the ABI as 64-bit integers and the step refuses (code ``REFUSED``, nothing
stepped) a count < 1 or > ``MAX_SUBSTEPS_PER_CALL`` and a non-finite or non-positive step: a count
that once wrapped around a 32-bit int made the step silently do nothing.

The twin's Pinocchio model is rebuilt in C++ from :func:`flexarm.native.model_arrays` (no boost
serialization: see :mod:`flexarm.native` for what that saves at build time); a joint type the arrays do
not carry is refused by name, with one warning and the Python path.

``fj_advance_batch`` steps several bound runs at once for :func:`flexarm.sim.simulate_batch`, over
OpenMP threads when the compiler has OpenMP (else on one; ``OMP_WAIT_POLICY`` defaults to PASSIVE).
"""

from __future__ import annotations

import ctypes
import functools
import warnings
import weakref
from pathlib import Path

import numpy as np

from flexarm import native
from flexarm.errors import ConfigError
from flexarm.native import enabled  # re-exported: FLEXARM_NATIVE=0 disables the step

ABI_VERSION = 8  # 6: the model crosses as flexarm.native.model_arrays, not serialised;
# 7: the chapter-6 laws in the loop (fj_set_hinf_law); 8: frame positions read strided rows, and in batches
# (fj_frame_positions_batch)
WHAT = "plant step"
SOURCE = native.register(Path(__file__).with_name("_plant.cpp"), abi=ABI_VERSION, what=WHAT)

_dp = ctypes.POINTER(ctypes.c_double)


def build(verbose: bool = True) -> Path:
    """Compile the plant step (if not cached) and return the path of its shared library; raises on
    failure (:func:`flexarm.native.build`)."""
    return native.build(SOURCE, abi=ABI_VERSION, what=WHAT, verbose=verbose)


def _declare(lib) -> None:
    vp, i, d, sz, i64 = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_size_t, ctypes.c_int64
    lib.fj_abi_version.restype = i
    lib.fj_create.restype = vp
    lib.fj_create.argtypes = [vp, sz, vp, sz, i, vp, vp, vp, vp]  # the model as native.model_arrays (ABI 6)
    lib.fj_clone.argtypes = [vp]
    lib.fj_clone.restype = vp
    lib.fj_destroy.argtypes = [vp]
    lib.fj_destroy.restype = None
    lib.fj_field.argtypes = [vp, vp, vp, vp]
    lib.fj_field.restype = None
    lib.fj_rk4.argtypes = [vp, vp, vp, d, i64, d, vp]  # the substep count is 64-bit (ABI 4)
    lib.fj_rk4.restype = i
    lib.fj_bind.argtypes = [vp, vp, vp, ctypes.c_long, d, i64, d]
    lib.fj_bind.restype = i
    lib.fj_max_substeps.restype = i64
    lib.fj_advance.argtypes = [vp, ctypes.c_long]
    lib.fj_advance.restype = i
    lib.fj_first_bad.argtypes = [vp, i, d]
    lib.fj_first_bad.restype = i
    lib.fj_frame_positions.argtypes = [vp, vp, ctypes.c_long, ctypes.c_long, i, vp]  # long rows, stride (ABI 8)
    lib.fj_frame_positions.restype = None
    lib.fj_frame_positions_batch.argtypes = [vp, i, vp, vp, vp, vp, vp, i]
    lib.fj_frame_positions_batch.restype = None
    lib.fj_advance_batch.argtypes = [vp, i, ctypes.c_long, vp, i]
    lib.fj_advance_batch.restype = None
    lib.fj_openmp.restype = i
    lib.fj_set_law.argtypes = [vp, i, i, vp, vp, vp, vp, vp, vp, vp]
    lib.fj_set_law.restype = i
    lib.fj_set_hinf_law.argtypes = [vp, i, i, i, i] + [vp] * 9
    lib.fj_set_hinf_law.restype = i
    lp = ctypes.POINTER(ctypes.c_long)
    lib.fj_run.argtypes = [vp, ctypes.c_long, ctypes.c_long, lp]
    lib.fj_run.restype = i
    lib.fj_run_batch.argtypes = [vp, i, ctypes.c_long, ctypes.c_long, vp, vp, i]
    lib.fj_run_batch.restype = None


def library():
    """The loaded library, or None (after one warning) when it cannot be built or loaded
    (:func:`flexarm.native.load`)."""
    return native.load(SOURCE, abi=ABI_VERSION, what=WHAT, declare=_declare, stacklevel=4,
                       check=lambda lib: lib.fj_abi_version() == ABI_VERSION
                       and lib.fj_max_substeps() == MAX_SUBSTEPS_PER_CALL)


def supports(plant, disturbances=()) -> bool:
    """The compiled step covers the plain case only: no disturbances, no payload, no continuous joints,
    a flexible-joint plant (a RigidPlant runs the Python RK4)."""
    if getattr(plant, "rigid", False):
        return False
    arm = plant.arm
    return not disturbances and plant.payload is None and arm.model.nq == arm.n == arm.model.nv


class NativePlant:
    """A compiled twin of one plant (its own Pinocchio Model/Data): RK4 steps and batch kinematics."""

    def __init__(self, plant, lib, like: NativePlant | None = None):
        self.lib, self.n = lib, plant.n
        if like is not None:  # a copy of a twin of the same plant: the model is copied, not rebuilt
            handle = lib.fj_clone(like.handle)
        else:
            arrays = [np.ascontiguousarray(a, dtype=float) for a in
                      (plant.stiffness, plant.link_damping, plant.motor_damping, plant.rotor_inertia)]
            ints, reals = native.model_arrays(plant.arm.model)  # ConfigError for a joint type it does not carry
            handle = lib.fj_create(ints.ctypes.data, ints.size, reals.ctypes.data, reals.size, self.n,
                                   *(a.ctypes.data for a in arrays))
        if not handle:
            raise RuntimeError("the native plant could not rebuild the Pinocchio model from its arrays")
        self.handle = handle
        self._law = None
        self._rk4 = lib.fj_rk4
        self._first_bad = lib.fj_first_bad
        self._bound = None
        self.origin = None  # (weakref to the plant, its fingerprint), set by native_plant

    def bind(self, X: np.ndarray, U: np.ndarray, h: float, m: int, bound: float):
        """Bind a run's buffers (C-contiguous float64, X (N, 4n) with X[0] set, U (N, n)); returns
        ``advance(k)``: checks U[k], writes X[k + 1] by m RK4 steps of size h and returns -1, or the index
        of the first bad entry of X[k + 1], or 4n + i for a bad U[k][i] (see ``fj_advance``)."""
        n = self.n
        assert X.flags.c_contiguous and U.flags.c_contiguous and X.dtype == U.dtype == np.float64
        assert X.shape[1:] == (4 * n,) and U.shape == (X.shape[0], n)
        m, h = _substeps(m, h)
        if self.lib.fj_bind(self.handle, X.ctypes.data, U.ctypes.data, X.shape[0], h, m, float(bound)) != 0:
            raise ConfigError(f"the compiled plant step refused {m} substeps of h = {h!r} s")  # not reached: checked
        self._bound = (X, U)  # keep the buffers alive while bound
        return functools.partial(self.lib.fj_advance, self.handle)

    def unbind(self) -> None:
        """Forget the run's buffers and law (the C side keeps no pointer to them)."""
        self.lib.fj_bind(self.handle, None, None, 0, 0.0, 0, 0.0)
        self.lib.fj_set_law(self.handle, 0, 0, None, None, None, None, None, None, None)
        self._bound = self._law = None

    def set_law(self, law, R: dict, logs: dict | None = None) -> None:
        """Bind a compiled law (:class:`flexarm.protocols.CompiledLaw`) and the run's tabulated reference
        ``R`` ({"q", "dq", "ddq", ...}: (N, n) C-contiguous float64, the rows of the bound run) for
        :meth:`run`; ``logs``: {name: (N, n) C-contiguous float64} for each signal in ``law.logs``, the rows the
        kernel writes sample by sample."""
        n = self.n
        kind = LAW_KERNELS[law.kernel]
        gains = [np.ascontiguousarray(g, dtype=float) for g in law.gains]
        assert all(g.shape == (n,) for g in gains)
        refs = [R[key] for key in ("q", "dq", "ddq")]
        assert all(r.flags.c_contiguous and r.dtype == np.float64 and r.shape[1:] == (n,) for r in refs)
        bufs = [logs[name] for name in law.logs] if law.logs else []
        assert all(b.flags.c_contiguous and b.dtype == np.float64 and b.shape == refs[0].shape for b in bufs)
        if law.kernel in CHAPTER6_LOGS:  # constants: the matrices, then the gain vectors, row-major
            assert law.logs == CHAPTER6_LOGS[law.kernel]
            consts = np.concatenate([np.ascontiguousarray(m, dtype=float).ravel() for m in law.matrices] + gains)
            assert consts.size == (4 * n * n + n if kind == 4 else 3 * n * n + 9 * n)
            refs += [R[key] for key in ("d3q", "d4q")]
            assert all(r.flags.c_contiguous and r.dtype == np.float64 and r.shape[1:] == (n,) for r in refs)
            opts = [int(o) for o in law.options] + [0] * (3 - len(law.options))
            ptrs = [b.ctypes.data for b in bufs] + [None] * (3 - len(bufs))
            code = self.lib.fj_set_hinf_law(self.handle, kind, *opts, consts.ctypes.data,
                                            *(r.ctypes.data for r in refs), *ptrs)
            gains = [consts]
        else:
            assert len(gains) == 4 and all(g.shape == (n,) for g in gains) and not law.logs and not law.matrices
            qoff = 2 * n if law.feedback == "motor" else 0
            code = self.lib.fj_set_law(self.handle, kind, qoff, *(g.ctypes.data for g in gains),
                                       *(r.ctypes.data for r in refs))
        if code != 0:  # not reached: the kinds and offsets are ours
            raise ConfigError(f"the compiled loop refused the law kernel {law.kernel!r}")
        self._law = (gains, refs, bufs)  # keep them alive while bound

    def run(self, k0: int, k1: int) -> tuple[int, int]:
        """Samples k0 <= k < k1 of the bound run with the bound law, in C: U[k] by the law, then
        ``advance(k)``. Returns (-1, k1) when all went through, else (code, k) of the first failing sample
        (the codes of ``advance``)."""
        k_fail = ctypes.c_long(k1)
        code = self.lib.fj_run(self.handle, int(k0), int(k1), ctypes.byref(k_fail))
        if code == REFUSED:  # not reached: the kernel binds before it runs
            raise ConfigError("the compiled loop has no bound run or law")
        return code, k_fail.value

    def __del__(self):
        handle = getattr(self, "handle", None)
        if handle:
            self.lib.fj_destroy(handle)
            self.handle = None

    def field(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x, u = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float)
        out = np.empty(4 * self.n)
        self.lib.fj_field(self.handle, x.ctypes.data, u.ctypes.data, out.ctypes.data)
        return out

    def rk4(self, x: np.ndarray, u: np.ndarray, h: float, m: int, bound: float = np.inf):
        """(x after m RK4 steps of size h, index of the first bad entry or -1)."""
        m, h = _substeps(m, h)
        x, u = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float)
        out = np.empty(4 * self.n)
        bad = self._rk4(self.handle, x.ctypes.data, u.ctypes.data, h, m, float(bound), out.ctypes.data)
        if bad == REFUSED:
            raise ConfigError(f"the compiled plant step refused {m} substeps of h = {h!r} s")  # not reached: checked
        return out, bad

    def frame_positions(self, Q: np.ndarray, fid: int) -> np.ndarray:
        """World positions (rows, 3) [m] of frame ``fid`` at the configurations Q (rows, n) [rad, m]: the
        same Pinocchio calls as ``arm.frame_position`` row by row. Rows of a state buffer (X[:, :n]) are
        read in place."""
        Q, stride = rows_of(Q, self.n)
        out = np.empty((len(Q), 3))
        if len(Q):
            self.lib.fj_frame_positions(self.handle, Q.ctypes.data, len(Q), stride, int(fid), out.ctypes.data)
        return out


def rows_of(Q, n: int) -> tuple[np.ndarray, int]:
    """(Q, row stride in doubles) for the C side: a float64 (rows, n) array whose rows are contiguous (a
    column slice of a C-contiguous buffer stays a view), else a contiguous copy."""
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != n:
        raise ConfigError(f"configurations must be (rows, {n}), got shape {Q.shape}")
    if Q.strides[1] != Q.itemsize or Q.strides[0] % Q.itemsize or Q.strides[0] < n * Q.itemsize:
        Q = np.ascontiguousarray(Q)
    return Q, (Q.strides[0] // Q.itemsize if len(Q) > 1 else n)


def frame_positions_batch(lib, natives, Qs, fids, threads: int) -> list[np.ndarray]:
    """:meth:`NativePlant.frame_positions` of ``natives[b]`` at ``Qs[b]``, frame ``fids[b]``, for every b in one
    C call over ``threads`` OpenMP threads (the same calls, so the same bits)."""
    B = len(natives)
    rows = [rows_of(Q, nat.n) for Q, nat in zip(Qs, natives, strict=True)]
    outs = [np.empty((len(Q), 3)) for Q, _ in rows]
    if B:  # the index arrays are named: a temporary's .ctypes.data would be freed before the call
        counts = np.array([len(Q) for Q, _ in rows], dtype=np.int_)  # C long
        strides = np.array([s for _, s in rows], dtype=np.int_)
        frames = np.array(fids, dtype=np.intc)
        lib.fj_frame_positions_batch((ctypes.c_void_p * B)(*(nat.handle for nat in natives)), B,
                                     (ctypes.c_void_p * B)(*(Q.ctypes.data for Q, _ in rows)),
                                     counts.ctypes.data, strides.ctypes.data, frames.ctypes.data,
                                     (ctypes.c_void_p * B)(*(out.ctypes.data for out in outs)), int(threads))
    return outs


#: the compiled law kernels (:class:`flexarm.protocols.CompiledLaw` ``kernel``) and their codes in ``fj_set_law``
LAW_KERNELS = {"motor_pd": 1, "pd_gravity": 2, "computed_torque": 3, "rigid_hinf": 4, "flexible_hinf": 5}
#: the chapter-6 kernels (``fj_set_hinf_law``) and the signals they log, in their order
CHAPTER6_LOGS = {"rigid_hinf": ("s",), "flexible_hinf": ("q2d", "s_m", "t_robust")}

#: what the compiled step returns when it refuses a substep count or step size (it then steps nothing)
REFUSED = -2
#: the largest substep count per call the compiled step takes (``fj_max_substeps``; 64-bit counts, ABI 4)
MAX_SUBSTEPS_PER_CALL = 2**31 - 1


def _substeps(m, h) -> tuple[int, float]:
    """The substep count ``m`` as an int in [1, MAX_SUBSTEPS_PER_CALL] with a finite step h > 0 [s];
    ConfigError otherwise (a count beyond the range is refused, never wrapped)."""
    if isinstance(m, (bool, np.bool_)) or not isinstance(m, (int, np.integer)) or not 1 <= m <= MAX_SUBSTEPS_PER_CALL:
        raise ConfigError(f"RK4 substeps must be an integer in [1, {MAX_SUBSTEPS_PER_CALL}], got {m!r}")
    h = float(h)
    if not (np.isfinite(h) and h > 0):
        raise ConfigError(f"the RK4 step must be finite and > 0 [s], got {h!r}")
    return int(m), h


#: idle compiled twins per plant, reused by the next run on the same plant (a twin rebuilds the Pinocchio
#: model and allocates its Data): {plant: (fingerprint, [NativePlant])}
_idle: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


#: the first twin made of each plant, which later twins copy (while it lives): {plant: (fingerprint, weakref)}
_first: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _fingerprint(plant) -> tuple:
    """What a compiled twin copies from ``plant``: its Pinocchio model (by identity; flexarm never edits a
    model in place) and the joint parameter values (the arrays are writable)."""
    return (id(plant.arm.model), *(np.asarray(a, dtype=float).tobytes() for a in
                                   (plant.stiffness, plant.link_damping, plant.motor_damping, plant.rotor_inertia)))


def native_plant(plant, disturbances=()) -> NativePlant | None:
    """A :class:`NativePlant` for ``plant`` when enabled, supported and buildable, else None. A twin handed
    back by :func:`release` after an earlier run on the same, unchanged plant is reused."""
    if not enabled() or not supports(plant, disturbances):
        return None
    lib = library()
    if lib is None:
        return None
    key = _fingerprint(plant)
    entry = _idle.get(plant)
    if entry is not None and entry[0] == key and entry[1]:
        try:
            return entry[1].pop()
        except IndexError:  # another thread took the last one
            pass
    proto = _first.get(plant)
    like = proto[1]() if proto is not None and proto[0] == key else None
    try:
        native = NativePlant(plant, lib, like=like)
        native.origin = (weakref.ref(plant), key)
        if like is None:
            _first[plant] = (key, weakref.ref(native))
        return native
    except Exception as exc:
        warnings.warn(f"flexarm: native plant step unavailable, using the Python path ({exc})",
                      RuntimeWarning, stacklevel=2)
        return None


def release(native: NativePlant | None) -> None:
    """Hand a twin back after a run (its buffers unbound) for the next run on the same plant."""
    origin = getattr(native, "origin", None)
    if origin is None:
        return
    plant = origin[0]()
    if plant is None or _fingerprint(plant) != origin[1]:
        return
    native.unbind()
    entry = _idle.setdefault(plant, (origin[1], []))
    if entry[0] != origin[1]:
        _idle[plant] = entry = (origin[1], [])
    if len(entry[1]) < 4:
        entry[1].append(native)
