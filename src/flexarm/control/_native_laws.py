"""Compiled per-sample steps of the chapter 3, 4 and 6 laws (``_laws.cpp``).

Profile (cProfile, 201 samples of the default constructions, bench_laws' recording): the analytic
:class:`~flexarm.control.AdaptiveController` and :class:`~flexarm.control.RobustController` spend their
sample in three Slotine-Li regressors along the predicted link motion (``derivatives_along``: three
Pinocchio regressor passes each behind the checked wrapper, ~66 µs per regressor on the panda), three
ABAs (``link_jet``), 22 argument checks and some sixty small array operations (``__call__`` itself ~175 µs):
0.6-1.8 ms per sample on scara2 and the panda. Every stage is needed (the central differences take three
points, the step h is the accuracy test's), so the whole step is compiled instead: one call does the link jet,
the regressors, the differences, q2d and its derivatives, u, the adaptation (or the robust terms) and the
Lyapunov function, with the same operations in the same order as the Python path, which stays the reference:
bitwise-identical results (``tests/test_native_laws.py``). The sums that were BLAS products (whose summation
order is the library's) are formed left to right in both paths (``_common.dot_rows``, ``dot_cols``, ``vdot``,
and the reference's Taylor shift ``_common.shift``): a change of round-off only, but one the central second
difference amplifies by 1/h², so it must be the same order in both. :class:`~flexarm.control.FlexibleHinf`'s
step ((6.4.3) along the reference, W ε, the robust and gravity terms) is compiled the same way.

Built and loaded by :mod:`flexarm.native` (cached by source hash, one warning and the Python path when it
cannot be built). ``FLEXARM_NATIVE=0`` or a law's ``native=False`` forces the Python path. The kernel
covers arms without continuous joints (``model.nq == n``) for the law's model and its ``jet_model``; the
logged V is formed in the kernel when the law's truth is its model (else in Python, the same sums). The
models cross as :func:`flexarm.native.model_arrays` (rebuilt by ``_pinocchio_model.hpp``, no boost
serialization), and the regressor is the library's own instantiation, the one the Python path calls.

The library is opened a second time as a :class:`ctypes.PyDLL` so that the calls keep the GIL: a kernel's
Pinocchio data and buffers are shared by every law on the same arms (and by copies of a law), and only one
step runs at a time.
"""

from __future__ import annotations

import ctypes
import warnings
import weakref
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from flexarm import native
from flexarm.errors import ConfigError

ABI_VERSION = 5  # 5: the models cross as flexarm.native.model_arrays, not serialised
WHAT = "law kernels (chapters 3, 4, 6)"
#: the kernel's source, registered for ``flexarm compile`` (:func:`flexarm.native.build_all`)
SOURCE = native.register(Path(__file__).with_name("_laws.cpp"), abi=ABI_VERSION, what=WHAT)


def build(verbose: bool = True) -> Path:
    """Compile the law kernels (if not cached) and return the path of their shared library; raises on failure
    (:func:`flexarm.native.build`)."""
    return native.build(SOURCE, abi=ABI_VERSION, what=WHAT, verbose=verbose)


def _declare(lib) -> None:
    vp, i, d, sz = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_size_t
    lib.fl_abi_version.restype = i
    lib.fl_abi_version.argtypes = []
    lib.fl_create.restype = vp
    lib.fl_create.argtypes = [vp, sz, vp, sz, vp, sz, vp, sz, i, vp, i]  # two models as native.model_arrays
    lib.fl_destroy.restype = None
    lib.fl_destroy.argtypes = [vp]
    lib.fl_link_regressor.restype = None
    lib.fl_link_regressor.argtypes = [vp, vp, vp, vp, vp, vp]
    lib.fl_link_jet.restype = None
    lib.fl_link_jet.argtypes = [vp, vp, vp, vp, vp, vp, vp, vp, vp]
    lib.fl_adaptive.restype = None
    lib.fl_adaptive.argtypes = [vp, vp, d, vp]
    lib.fl_robust.restype = None
    lib.fl_robust.argtypes = [vp, vp, d, vp]
    lib.fl_hinf.restype = None
    lib.fl_hinf.argtypes = [vp, vp, i, i, i, vp]
    lib.fl_rigid.restype = None
    lib.fl_rigid.argtypes = [vp, vp, i, vp]


_pydll = None


def library():
    """The kernels as a :class:`ctypes.PyDLL` (calls keep the GIL), or None when they cannot be built or
    loaded or ``FLEXARM_NATIVE=0`` (:func:`flexarm.native.load` warns once)."""
    global _pydll
    lib = native.load(SOURCE, abi=ABI_VERSION, what=WHAT, declare=_declare, stacklevel=5,
                      check=lambda lib: lib.fl_abi_version() == ABI_VERSION)
    if lib is None:
        return None
    if _pydll is None or _pydll._handle != lib._handle:
        py = ctypes.PyDLL(lib._name, handle=lib._handle)
        _declare(py)
        _pydll = py
    return _pydll


def supports(model, jet_model) -> bool:
    """The kernel's case: no continuous joints in the law's model nor in its jet model (``nq == nv == n``)."""
    return all(m.arm.model.nq == m.arm.model.nv == m.n for m in (model, jet_model))


class LawKernel:
    """The compiled steps bound to one model's link arm (regressor) and one jet model's arm (ABA).

    Parameters
    ----------
    model : FlexibleJointArm
        The law's model (its arm's base parameters give the regressor's columns).
    jet_model : FlexibleJointArm
        The model predicting q̈1, q⃛1.
    lib : ctypes.PyDLL
        From :func:`library`.
    """

    def __init__(self, model, jet_model, lib):
        self.lib, self.n = lib, model.n
        base = model.arm.base_parameters()
        self.r1 = base.size + model.n
        self.size = 3 * model.n + self.r1
        self._cols = np.ascontiguousarray(base.columns, dtype=np.int64)
        # ConfigError for a joint type the arrays do not carry (kernel() then warns and keeps the Python path)
        self._arrays = [*native.model_arrays(model.arm.model), *native.model_arrays(jet_model.arm.model)]
        handle = lib.fl_create(*(x for a in self._arrays for x in (a.ctypes.data, a.size)), self.n,
                               self._cols.ctypes.data, base.size)
        if not handle:
            raise RuntimeError("the law kernel could not rebuild the Pinocchio models from their arrays")
        self.handle = handle
        weakref.finalize(self, lib.fl_destroy, handle)
        # per-step output buffers (the calls hold the GIL: one step at a time) and the input sizes
        n, r1 = self.n, self.r1
        sizes = {"adaptive": (17 * n + 2 * self.size + 2, 6 * n + 2 * self.size + n * r1 + 2),
                 "robust": (16 * n + 2 * self.size + 4, 14 * n + 2 * r1 + 2),
                 "hinf": (18 * n + 3 * n * n, 4 * n),
                 "rigid": (6 * n + 4 * n * n, 2 * n)}
        self.input_sizes = {key: size_in for key, (size_in, _) in sizes.items()}
        self.output_sizes = {key: size_out for key, (_, size_out) in sizes.items()}

    def link_regressor(self, q, v, a, v_ref) -> np.ndarray:
        """Y_1 (n, r + n) of :meth:`FlexibleJointArm.link_regressor` (trusted float64 (n,) inputs)."""
        out = np.empty((self.n, self.r1))
        args = [np.ascontiguousarray(x, dtype=float) for x in (q, v, a, v_ref)]
        self.lib.fl_link_regressor(self.handle, *(x.ctypes.data for x in args), out.ctypes.data)
        return out

    def link_jet(self, q1, v1, q2, v2, Ks, D) -> tuple[np.ndarray, np.ndarray]:
        """(q̈1, q⃛1) of :func:`flexarm.control._common.link_jet` with the jet model's Ks, D."""
        a1, j1 = np.empty(self.n), np.empty(self.n)
        args = [np.ascontiguousarray(x, dtype=float) for x in (q1, v1, q2, v2, Ks, D)]
        self.lib.fl_link_jet(self.handle, *(x.ctypes.data for x in args), a1.ctypes.data, j1.ctypes.data)
        return a1, j1

    # Each step writes its outputs into ``frame.out`` and returns that array: the frame is its law's own (see
    # flexarm.control._common.native_frame), so views of it stay the law's until its next call; what the law
    # keeps beyond that (its torque, its estimates) it copies.
    def adaptive(self, frame: Frame, eden: float) -> np.ndarray:
        """One analytic :class:`AdaptiveController` step on ``frame`` (layout in ``_laws.cpp``): ``frame.out``
        (6n + 2 size + n r1 + 2,)."""
        self.lib.fl_adaptive(self.handle, frame.ptr, eden, frame.out_ptr)
        return frame.out

    def robust(self, frame: Frame, h: float) -> np.ndarray:
        """One analytic :class:`RobustController` step on ``frame``: ``frame.out`` (14n + 2 r1 + 2,)."""
        self.lib.fl_robust(self.handle, frame.ptr, h, frame.out_ptr)
        return frame.out

    def hinf(self, frame: Frame, feedback: int, robust: int, gravity: int) -> np.ndarray:
        """One :class:`FlexibleHinf` step on ``frame``: ``frame.out`` (4n,): u, q2d, s_m, t_robust."""
        self.lib.fl_hinf(self.handle, frame.ptr, feedback, robust, gravity, frame.out_ptr)
        return frame.out

    def rigid(self, frame: Frame, measured: bool) -> np.ndarray:
        """One :class:`RigidHinf`/:class:`RigidH2` step on ``frame``: ``frame.out`` (2n,): u, s."""
        self.lib.fl_rigid(self.handle, frame.ptr, 1 if measured else 0, frame.out_ptr)
        return frame.out


class Frame:
    """One law's buffers of one compiled step: the input ``buf`` (address ``ptr``) and the output ``out``
    (``out_ptr``), which the step rewrites at every call. The law writes the per-sample inputs every call and the
    constant ones (gains, bounds, the models' parameters) through :meth:`constants`, which rewrites a segment only
    when the law or one of its objects changed (compared by identity: a gain reassigned); ``views`` holds what the
    law reads of ``out`` (made once).

    Parameters
    ----------
    size : int
        Length of the step's input (``LawKernel.input_sizes``).
    size_out : int
        Length of its output (``LawKernel.output_sizes``).
    """

    __slots__ = ("_segments", "buf", "out", "out_ptr", "ptr", "views")

    def __init__(self, size: int, size_out: int = 0):
        self.buf = np.empty(size)
        self.ptr = self.buf.ctypes.data
        self.out = np.zeros(size_out)
        self.out_ptr = self.out.ctypes.data
        self.views = None
        self._segments: dict[int, tuple] = {}

    def constants(self, owner, start: int, items: tuple) -> None:
        """Write ``items`` (arrays and floats, concatenated) at ``start`` unless the same ``owner`` wrote the same
        objects there last."""
        ids = (id(owner), *map(id, items))  # the stored items stay alive: their ids cannot be reused meanwhile
        last = self._segments.get(start)
        if last is not None and last[0] == ids:
            return
        flat = np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in items])
        self.buf[start:start + flat.size] = flat
        self._segments[start] = (ids, owner, items)

_KERNELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def kernel(model, jet_model) -> LawKernel | None:
    """The (cached) kernel of ``model`` and ``jet_model``, or None for the Python path (no library, an arm
    with continuous joints, or, with one warning, a joint type :func:`flexarm.native.model_arrays` does not
    carry)."""
    if not native.enabled() or not supports(model, jet_model):
        return None
    lib = library()
    if lib is None:
        return None
    return _cached(model, jet_model, lib)


def arm_kernel(arm) -> LawKernel | None:
    """The (cached) kernel of a :class:`~flexarm.RigidArm` alone (the rigid laws: M, C, G of ``arm``), or None."""
    model = SimpleNamespace(arm=arm, n=arm.n)
    if not native.enabled() or not supports(model, model):
        return None
    lib = library()
    return None if lib is None else _cached(model, model, lib)


def _cached(model, jet_model, lib) -> LawKernel | None:
    """The kernel of the two arms, made once; None (after one warning per pair of arms, then the Python path)
    when an arm has a joint type :func:`flexarm.native.model_arrays` does not carry."""
    inner = _KERNELS.setdefault(model.arm, weakref.WeakKeyDictionary())
    k = inner.get(jet_model.arm)
    if k is None:
        try:
            k = LawKernel(model, jet_model, lib)
        except ConfigError as exc:
            warnings.warn(f"flexarm: native {WHAT} unavailable for this arm, using the Python path ({exc})",
                          RuntimeWarning, stacklevel=4)
            k = False  # remembered: one warning per pair of arms
        inner[jet_model.arm] = k
    return k or None
