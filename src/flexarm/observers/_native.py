"""Optional compiled kernels of the chapter-5 sliding observers and tracking laws (``_sliding.cpp``).

Two compiled twins, each with its own Pinocchio Model/Data rebuilt from the arm's :func:`flexarm.native.model_arrays`
and the inertias of the link parameters in use (a :class:`~flexarm.observers.sliding.LinkModel`'s
realised inertial vector π, 10 per body, and its dampings D, pushed again whenever the LinkModel's
parameters change):

* :class:`ObserverTwin`: one sample of :meth:`SlidingObserver.update
  <flexarm.observers.sliding.SlidingObserver.update>` after the first (the q1 interval means, x1(t) and
  θ(t) at the RK4 instants, the m RK4 steps of (5.4.2), with the robust term t of (5.5.7) when ρ ≠ 0);
* :class:`LinksTwin`: θd of (5.3.1)/(5.4.8) with its analytic θ̇d, θ̈d along the model-predicted link
  motion (``_Tracking.theta_d_derivatives`` of :mod:`flexarm.control.tracking`), M(q1) and Y_d, and a whole
  sample of FullStateTracking or of ObserverTracking (with its observer's update: :meth:`LinksTwin.observer_law`)
  in one call, and of AdaptiveObserverTracking with its step of (5.5.10) (:meth:`LinksTwin.adaptive_law`: Y_dᵀ ŝ,
  the clip, P̂ = B σ̂, then the next P̂'s π realised and set in the twin, which keeps it for the next sample).

The Python paths stay the reference: the C++ does the same arithmetic in the same order (no
matrix-vector product on either side: the Coriolis terms are velocity products by a zero-gravity RNEA,
see :mod:`flexarm.observers.sliding`; the squared norms of the robust term numpy's pairwise sums),
compiled without FMA contraction, and gives bitwise identical results (``tests/test_native_observer.py``).
Each call passes one float64 workspace owned by the twin (its address computed once: a numpy array's
``.ctypes`` costs more than the call), inputs copied in, outputs copied out. Built on first use by
:mod:`flexarm.native` (one warning and the Python path when it cannot be; ``FLEXARM_NATIVE=0`` disables it).

A twin holds no state across calls besides the parameters it was given: the observer's memory (x̂, the
previous sample, ...) stays in the Python object and is passed in on every call, so ``memory()`` /
``set_memory()`` and copies of an observer work as on the Python path. Only arms whose joints all have
one configuration coordinate (no continuous joints) are covered.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from flexarm import native

ABI_VERSION = 6  # 5: the models cross as flexarm.native.model_arrays, not serialised; 6: the ch5 law samples
# test their torque and copy their results into the kept buffer themselves
WHAT = "sliding observer and tracking kernels"
SOURCE = native.register(Path(__file__).with_name("_sliding.cpp"), abi=ABI_VERSION, what=WHAT)


def _declare(lib) -> None:
    vp, i, d, sz = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_size_t
    lib.fso_abi_version.restype = i
    lib.fso_create.restype = vp
    lib.fso_create.argtypes = [vp, sz, vp, sz, i, i, d, i] + [vp] * 9  # the model as native.model_arrays
    lib.fso_destroy.argtypes = [vp]
    lib.fso_destroy.restype = None
    lib.fso_set_links.argtypes = [vp, vp, vp]
    lib.fso_set_links.restype = None
    lib.fso_set_robust.argtypes = [vp, vp, d, d, d]
    lib.fso_set_robust.restype = None
    lib.fso_update.argtypes = [vp, vp, i]
    lib.fso_update.restype = i
    lib.fso_rhs.argtypes = [vp, vp]
    lib.fso_rhs.restype = None
    lib.fso_split.argtypes = [vp]
    lib.fso_split.restype = i
    lib.fsl_create.restype = vp
    lib.fsl_create.argtypes = [vp, sz, vp, sz, i, vp, vp, vp, vp, i, vp]
    lib.fsl_destroy.argtypes = [vp]
    lib.fsl_destroy.restype = None
    lib.fsl_set_links.argtypes = [vp, vp, vp]
    lib.fsl_set_links.restype = None
    lib.fsl_theta_derivatives.argtypes = [vp, vp, i]
    lib.fsl_theta_derivatives.restype = None
    lib.fsl_set_gains.argtypes = [vp, vp, i]
    lib.fsl_set_gains.restype = None
    lib.fsl_full_state.argtypes = [vp, vp]
    lib.fsl_full_state.restype = None
    lib.fsl_observer_law.argtypes = [vp, vp, vp, i, i, vp]
    lib.fsl_observer_law.restype = i
    lib.fsl_set_adaptive.argtypes = [vp, i, vp, vp, vp, vp, d, vp, i, i, d, vp, vp, vp]
    lib.fsl_set_adaptive.restype = None
    lib.fsl_adaptive_law.argtypes = [vp, vp, vp, i, vp]
    lib.fsl_adaptive_law.restype = i


def library():
    """The loaded library, or None (after one warning) when it cannot be built or loaded, or when
    ``FLEXARM_NATIVE=0`` (:func:`flexarm.native.load`)."""
    return native.load(SOURCE, abi=ABI_VERSION, what=WHAT, declare=_declare, stacklevel=5,
                       check=lambda lib: lib.fso_abi_version() == ABI_VERSION)


def build(verbose: bool = True) -> Path:
    """Compile the kernels (if not cached) and return the path of the shared library; raises on failure."""
    return native.build(SOURCE, abi=ABI_VERSION, what=WHAT, verbose=verbose)


def supports(links) -> bool:
    """The twins cover arms whose Pinocchio configuration is the joint angles (no continuous joints)."""
    model = links.arm.model
    return model.nq == model.nv == links.n and model.njoints == links.n + 1


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


class _Twin:
    """A C++ object of the library bound to one LinkModel's kinematics; the parameters follow the LinkModel."""

    _destroy = ""

    def __init__(self, lib, links):
        self.lib, self.n = lib, links.n
        self._links_P = None  # the LinkModel.P array last pushed (LinkModel.set makes a new one on change)
        # the model as arrays (ConfigError for a joint type they do not carry: twin() warns, Python path)
        self._model = native.model_arrays(links.arm.model)
        self._model_args = tuple(x for a in self._model for x in (a.ctypes.data, a.size))
        self._pi = np.zeros(10 * links.n)
        self._D = np.zeros(links.n)
        self._pi_p, self._D_p = self._pi.ctypes.data, self._D.ctypes.data

    def sync(self, links) -> None:
        """Push the realised π and D of ``links`` when they changed since the last push."""
        if links.P is not self._links_P:
            self._pi[:] = links.pi
            self._D[:] = links.D
            self._set(self.handle, self._pi_p, self._D_p)
            self._links_P = links.P

    def __del__(self):
        handle = getattr(self, "handle", None)
        if handle:
            getattr(self.lib, self._destroy)(handle)
            self.handle = None

    def __copy__(self):
        raise TypeError(f"{type(self).__name__} is not copied: its owner builds a new one (see __getstate__)")

    __deepcopy__ = __copy__


class ObserverTwin(_Twin):
    """Compiled :meth:`SlidingObserver.update <flexarm.observers.sliding.SlidingObserver.update>` of one observer.

    Parameters
    ----------
    lib : ctypes.CDLL
        :func:`library`.
    obs : SlidingObserver
        The observer (gains, T, substeps, boundary layer, the RK4 instants' table, ρ of a robust one).
    """

    _destroy = "fso_destroy"

    def __init__(self, lib, obs):
        super().__init__(lib, obs.links)
        n = obs.n
        literal = obs.layer_time == 0.0
        slope = np.zeros(n) if literal else obs._slope
        keep = [_c(a) for a in (obs.Ks, obs.Jm, obs.Dm, obs.Q, obs.L1, obs.G1, obs.G2, slope, obs._coef)]
        handle = lib.fso_create(*self._model_args, n, obs.m, obs.T, int(literal),
                                *(a.ctypes.data for a in keep))
        if not handle:
            raise RuntimeError("the compiled observer could not load the Pinocchio model")
        self.handle = handle
        self._set = lib.fso_set_links
        rho = getattr(obs, "rho", None)
        if rho is not None:
            lib.fso_set_robust(handle, _c(rho).ctypes.data, float(obs.lam), float(obs.t_layer),
                               float(obs.layer_time))
        self.robust = rho is not None and bool(np.any(rho))
        self._update = lib.fso_update
        # workspace: prev (4n), q21, v21, a2, u, tau_s, x1h, x2h, q1c (n each), ζ
        self._W = W = np.zeros(12 * n + 1)
        self._Wp = W.ctypes.data
        self._prev, self._q21, self._v21, self._a2, self._u = W[:4 * n], W[4 * n:5 * n], W[5 * n:6 * n], \
            W[6 * n:7 * n], W[7 * n:8 * n]
        self._tau_s, self._x1h, self._x2h, self._q1c = W[8 * n:9 * n], W[9 * n:10 * n], W[10 * n:11 * n], \
            W[11 * n:12 * n]
        self.last_zeta = 0.0  #: ζ of (5.5.6) at the last rhs evaluation (robust observers with ρ ≠ 0)

    def update(self, prev, q21, v21, a2, u, tau_s, x1h, x2h):
        """One sample from the memory (prev (4n), x̂1, x̂2) and the motor sample; ``tau_s`` the filtered
        mean spring torque, or None to compute it from u and a2. Returns (prev, x̂1, x̂2, q1c, evaluations),
        fresh arrays."""
        self._prev[:] = prev
        self._q21[:] = q21
        self._v21[:] = v21
        self._a2[:] = a2
        self._u[:] = u
        if tau_s is not None:
            self._tau_s[:] = tau_s
        self._x1h[:] = x1h
        self._x2h[:] = x2h
        count = self._update(self.handle, self._Wp, tau_s is not None)
        if self.robust:
            self.last_zeta = float(self._W[-1])
        return self._prev.copy(), self._x1h.copy(), self._x2h.copy(), self._q1c.copy(), count

    @property
    def split(self) -> bool:
        """True when the kernel runs Pinocchio's ABA and RNEA split at the configuration (joint transforms and
        articulated inertias shared by the evaluations at one link position; every joint 1-DOF revolute or
        prismatic), False when it calls pinocchio::aba / rnea per evaluation: the same bits either way."""
        return bool(self.lib.fso_split(self.handle))

    def rhs(self, x1, theta, x1h, x2h) -> tuple[np.ndarray, np.ndarray]:
        """(x̂̇1, x̂̇2) of (5.4.2) at one instant."""
        n = self.n
        W = np.concatenate([x1, theta, x1h, x2h, np.zeros(2 * n)])
        self.lib.fso_rhs(self.handle, W.ctypes.data)
        return W[4 * n:5 * n].copy(), W[5 * n:].copy()


class LinksTwin(_Twin):
    """Compiled θd, θ̇d, θ̈d (and M̂, Y_d) of a chapter-5 tracking law's link model.

    Parameters
    ----------
    lib : ctypes.CDLL
        :func:`library`.
    links : LinkModel
        The law's link model (its kinematics and base-parameter columns; its parameters are pushed by
        :meth:`sync`).
    Ks, K1, K2 : (n,)
        Stiffness [N m/rad] and the gains K1 [1/s], K2 [N m s/rad].
    consts : (13,)
        The steps and Taylor coefficients of the Python path (hj, 2 hj, h, 2 h, h², then τ, τ²/2, τ³/6, τ⁴/24
        for τ = +h and τ = -h), passed in so that both paths use the same doubles.
    """

    _destroy = "fsl_destroy"

    def __init__(self, lib, links, Ks, K1, K2, consts):
        super().__init__(lib, links)
        n, r = self.n, links.r
        keep = [_c(a) for a in (Ks, K1, K2, consts)]
        cols = np.ascontiguousarray(links.base.columns, dtype=np.int64)
        handle = lib.fsl_create(*self._model_args, n, *(a.ctypes.data for a in keep), r, cols.ctypes.data)
        if not handle:
            raise RuntimeError("the compiled tracking kernel could not load the Pinocchio model")
        self.handle = handle
        self._set = lib.fsl_set_links
        self._theta = lib.fsl_theta_derivatives
        # workspace: R (5, n), q1, v1, q2, v2, then θd, θ̇d, θ̈d, s, e (n each), M (n, n), Y_d (n, r + n)
        self._W = W = np.zeros(14 * n + n * n + n * (r + n))
        self._Wp = W.ctypes.data
        self._R = W[:5 * n].reshape(5, n)
        self._in = W[5 * n:9 * n].reshape(4, n)
        self._out = W[9 * n:14 * n].reshape(5, n)
        self._M = W[14 * n:14 * n + n * n].reshape(n, n)
        self._Y = W[14 * n + n * n:].reshape(n, r + n)
        self._Wf = self._Wo = None  # the workspaces of full_state and observer_law, made on first use

    def set_gains(self, G, feedforward: bool) -> None:
        """The law's constant factors G (6, n): FullStateTracking (Jm/Ks, Dm/Ks, K4/Ks, Jm/Ks², 0, 0),
        ObserverTracking (Dm/Ks, K3, K4, κ Jm, (1 - κ) Jm/Ks, Dm + K4) with ``feedforward`` = κ ≠ 1."""
        G = _c(G)
        self.lib.fsl_set_gains(self.handle, G.ctypes.data, int(feedforward))

    def full_state(self, ref, q1, v1, q2, v2):
        """One sample of FullStateTracking: (u, θd, e_kθ, V), fresh arrays and a float."""
        n = self.n
        W = self._Wf
        if W is None:
            self._Wf = W = np.zeros(17 * n + 1 + n * n)
            self._Wfp = W.ctypes.data
            self._Wf_in = W[:9 * n]
        np.concatenate((ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q, q1, v1, q2, v2), out=self._Wf_in)
        self.lib.fsl_full_state(self.handle, self._Wfp)
        out = W[9 * n:12 * n + 1].copy()
        return out[:n], out[n:2 * n], out[2 * n:3 * n], float(out[3 * n])

    def observer_law(self, obs_twin, prev, q21, v21, a2, u, tau_s, x1h, x2h, ref, regressor: bool):
        """One sample of ObserverTracking with its observer's update (``obs_twin``, an :class:`ObserverTwin`
        synced with the observer's LinkModel) from the observer's memory (prev (4n), x̂1, x̂2) and the motor
        sample. Returns (prev, x̂1, x̂2, q1c, evaluations, ζ, u, θd, e_kθ, ŝ_q, w, V (1,), Y_d or None) (see
        :meth:`_results`), or None when the torque is not finite."""
        n = self.n
        W = self._Wo
        if W is None:
            rn = self._Y.shape[1]
            self._Wo = W = np.zeros(27 * n + 2 + n * rn + n * n)
            self._Wop = W.ctypes.data
            self._Wo_head = W[:17 * n + 1]
            self._Wo_kept = self._result_buffer()
            self._Wo_Y = W[22 * n + 2:22 * n + 2 + n * rn].reshape(n, rn)
        self._load(self._Wo_head, prev, q21, v21, a2, u, tau_s, x1h, x2h, ref)
        kept = self._Wo_kept
        count = self.lib.fsl_observer_law(self.handle, obs_twin.handle, self._Wop, tau_s is not None, int(regressor),
                                          kept[2])
        res = self._results(count, kept)
        return None if res is None else (*res, self._Wo_Y.copy() if regressor else None)

    _PLACEHOLDER = np.zeros(1)

    def _load(self, head, prev, q21, v21, a2, u, tau_s, x1h, x2h, ref) -> None:
        """The sample's inputs into ``head``, the first 17n + 1 entries of an observer-law workspace (layout:
        fsl_observer_law in _sliding.cpp): the observer's memory and the motor sample (8n), τ_s (n), x̂1, x̂2 (2n),
        q1c (n), ζ (1), the reference rows (5n), in one copy. q1c and ζ are outputs and τ_s is not read without
        one (given_tau_s = 0): their slots get placeholders."""
        np.concatenate((prev, q21, v21, a2, u, u if tau_s is None else tau_s, x1h, x2h, x1h, self._PLACEHOLDER,
                        ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q), out=head)

    def _result_buffer(self):
        """The copy of an observer-law workspace's results (its first 22n + 2 entries) that the kernel writes after
        a sample with a finite torque and :meth:`_results` hands out, its views (made once): prev, x̂1, x̂2, q1c,
        u, θd, e_kθ, ŝ_q, w, V (1,), and its address."""
        n = self.n
        C = np.zeros(22 * n + 2)
        o = 17 * n + 1
        return C, (C[:4 * n], C[9 * n:10 * n], C[10 * n:11 * n], C[11 * n:12 * n],
                   *(C[o + k * n:o + (k + 1) * n] for k in range(5)), C[22 * n + 1:22 * n + 2]), C.ctypes.data

    def _results(self, count, kept):
        """(prev, x̂1, x̂2, q1c, evaluations, ζ, u, θd, e_kθ, ŝ_q, w, V (1,)) of an observer-law sample that
        returned ``count``, or None when its torque was not finite (``count`` -1: the kernel then leaves
        ``kept`` as it was, nothing of the sample kept). The arrays are views of ``kept``, which the next finite
        sample rewrites (the observer's memory and estimate advance in place, the logged values are the loop's
        copies), but u, a fresh array."""
        if count < 0:
            return None
        C, v, _ = kept
        return (*v[:4], count, float(C[12 * self.n]), v[4].copy(), *v[5:])

    def push(self, links) -> None:
        """Push the realised π and D of ``links`` now, changed or not (:meth:`sync` pushes on a change only;
        after :meth:`adaptive_law` the twin's inertias are its own P̂'s, which ``links`` does not follow)."""
        self._links_P = None
        self.sync(links)

    def set_adaptive(self, links, basis, gamma, lower, upper, T: float, phi, *, surface: bool, on_surface: bool,
                     prediction: float) -> None:
        """The constants of the compiled adaptive step of (5.5.10) (:meth:`adaptive_law`).

        Parameters
        ----------
        links : LinkModel
            The law's link model: its realisation π = π0 + K⁺(π_b - K π0) (``_pi0``, ``_Kpinv``, ``_Kpi0``).
        basis : (r + n, a) or None
            B of P̂ = B σ̂ (the law's ``scales``), or None: the estimate is P̂ itself (a = r + n).
        gamma, lower, upper : (a,)
            Γ [per unit of Y_dᵀ ŝ_q] and the clip box of the adapted coordinates.
        T : float
            Sample time [s].
        phi : (n,)
            The observer's boundary layer φ = Λ1 τ_b [rad] (the on-surface test |q1c - x̂1| < φ).
        surface, on_surface : bool
            ŝ_q + w drives the step (``adaptation_velocity="surface"``); hold the step off the sliding surface
            (``adapt_on_surface``).
        prediction : float
            c of the composite term + c w (``prediction_gain``).
        """
        n, r = self.n, links.r
        a = r + n if basis is None else basis.shape[1]
        keep = [_c(x) for x in (gamma, lower, upper, phi, links._Kpinv, links._pi0, links._Kpi0)]
        if basis is not None:
            keep.append(_c(basis))
        for x, size, label in zip(keep, (a, a, a, n, 10 * n * r, 10 * n, r, (r + n) * a),
                                  ("gamma", "lower", "upper", "phi", "Kpinv", "pi0", "Kpi0", "basis"), strict=False):
            if x.size != size:
                raise ValueError(f"{label} has {x.size} entries, expected {size}")
        self.lib.fsl_set_adaptive(self.handle, a, keep[7].ctypes.data if basis is not None else None,
                                  *(x.ctypes.data for x in keep[:3]), float(T), keep[3].ctypes.data, int(surface),
                                  int(on_surface), float(prediction), *(x.ctypes.data for x in keep[4:7]))
        rn = r + n
        base = 27 * n + 2 + n * rn + n * n  # after observer_law's workspace
        # workspace: observer_law's, then the estimate c (a), P̂ (r + n) (in: this sample's; out: the next one's),
        # ĉ̇ (a), P̂̇ (r + n), status
        self._Wa = W = np.zeros(base + 2 * a + 2 * rn + 1)
        self._Wap = W.ctypes.data
        self._Wa_head = W[:17 * n + 1]
        self._Wa_kept = self._result_buffer()
        self._Wa_c, self._Wa_P = W[base:base + a], W[base + a:base + a + rn]
        self._Wa_base, self._Wa_a = base, a

    def adaptive_law(self, obs_twin, prev, q21, v21, a2, u, tau_s, x1h, x2h, ref, estimate=None):
        """One sample of AdaptiveObserverTracking: :meth:`observer_law` with Y_d, then the adaptive step of
        (5.5.10) from :meth:`set_adaptive` (the next sample's P̂ realised in the twin, which ``links`` then
        does not follow: see :meth:`push`).

        ``estimate`` = (ĉ, P̂) of this sample (σ̂ or P̂, and P̂) when the twin does not hold them already (its
        last call's results); None: the twin's. Returns (prev, x̂1, x̂2, q1c, evaluations, ζ, u, θd, e_kθ, ŝ_q, w, V (1,),
        ĉ, P̂, ĉ̇, P̂̇ of the next sample, status: 0 stepped, 1 held off the sliding surface, 2 a non-finite
        P̂, not realised) (see :meth:`_results`; the estimates fresh arrays), or None when the torque is not finite.
        """
        if estimate is not None:
            self._Wa_c[:] = estimate[0]
            self._Wa_P[:] = estimate[1]
        self._load(self._Wa_head, prev, q21, v21, a2, u, tau_s, x1h, x2h, ref)
        kept = self._Wa_kept
        count = self.lib.fsl_adaptive_law(self.handle, obs_twin.handle, self._Wap, tau_s is not None, kept[2])
        res = self._results(count, kept)
        if res is None:
            return None
        b, a = self._Wa_base, self._Wa_a
        rn = self._Y.shape[1]
        E = self._Wa[b:].copy()  # (fresh: the law compares its estimates by identity)
        return (*res, E[:a], E[a:a + rn], E[a + rn:2 * a + rn], E[2 * a + rn:2 * a + 2 * rn], int(E[-1]))

    def theta_derivatives(self, ref, q1, v1, q2, v2, mass: bool = False, regressor: bool = False):
        """(θd, θ̇d, θ̈d, s, e, M̂ or None, Y_d or None) at (q1, v1, q2, v2) for the reference sample ``ref``,
        fresh arrays (M̂ with ``mass``, Y_d (n, r + n) of (5.2.3) at (q1, q̇1, q̇r, q̈r) with ``regressor``)."""
        R, X = self._R, self._in
        R[0], R[1], R[2], R[3], R[4] = ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q
        X[0], X[1], X[2], X[3] = q1, v1, q2, v2
        self._theta(self.handle, self._Wp, int(mass) | 2 * int(regressor))
        out = self._out.copy()
        return (out[0], out[1], out[2], out[3], out[4], self._M.copy() if mass else None,
                self._Y.copy() if regressor else None)


def twin(kind, *args):
    """A twin of ``kind`` (:class:`ObserverTwin` or :class:`LinksTwin`) when the library is enabled and
    loads, else None (the caller keeps its Python path; a failing twin construction warns once)."""
    lib = library()
    if lib is None:
        return None
    try:
        return kind(lib, *args)
    except Exception as exc:
        import warnings
        warnings.warn(f"flexarm: native {WHAT} unavailable, using the Python path ({exc})", RuntimeWarning,
                      stacklevel=3)
        return None
