"""The sliding observer of Canudas de Wit and Slotine (1991) for the link subsystem, thesis (5.4.1)-(5.4.7).

Link subsystem (5.2.4) with x1 = q1, x2 = q̇1 and θ = Ks q2 (5.2.1):

    ẋ1 = x2,   ẋ2 = β(x1, x2) + M⁻¹(x1) θ,   β(x1, x2) = -M⁻¹(x1)[C(x1, x2) x2 + G(x1) + D x2 + Ks x1]  (5.4.1)

(the print's "C(x1, x2) + G" lacks the vector x2). The observer (5.4.2) is

    x̂̇1 = Γ1 x̃1 + Λ1 sgn(x̃1) + x̂2
    x̂̇2 = Γ2 x̃1 + Λ2 sgn(x̃1) + β(x1, x̂2) + M⁻¹(x1) θ,        x̃i = xi - x̂i,

with the state-dependent Λ2 of (5.4.7), Λ2 = M⁻¹(x1)(Q - C(x1, x̂2) - D) Λ1, which puts the reduced
dynamics on the sliding surface x̃1 = 0 at ẋ̃2 = -M⁻¹(C(x1, x2) + Q) x̃2 (5.4.4); on the surface
|x̃2i| < λ1i (Remark 5.4.1).

Where x1 comes from (A5.1, (5.2.5), section 5.6). Only the motors are measured (``measures = {q2, v2,
a2}``); the link position fed to β is computed from the motor equation:

    q1c = q2 + Ks⁻¹(Jm q̈2c + Dm q̇2 - u),

with q̈2c the sensors' backward difference of the measured motor velocity (5.7) and u the torque that was
*held during the interval over which q̈2c was measured* (u(k-1) at sample k): the motor equation holds
with that torque, so the residual of q1c is Ks⁻¹Jm(q̈2c - q̈2(t_k⁻)) ≈ Ks⁻¹Jm q⃛2 T/2 (≈ 1e-5 rad on the
SCARA). Using u(k) would need the estimate that u(k) is computed from: an algebraic loop.

Digital implementation (the thesis does not say; this is the choice made here):

* Timing of q1c. q̈2c = (q̇2(k) - q̇2(k-1))/T is the *mean* motor acceleration over [t_{k-1}, t_k], so
  (5.2.5) is used in its interval-mean form, which holds exactly under the held torque:
  mean q1 = mean q2 + Ks⁻¹(Jm q̈2c + Dm (q2(k) - q2(k-1))/T - u(k-1)), mean q2 from the cubic Hermite of
  (q2, q̇2). x1(t) on [t_{k-1}, t_k] is the quadratic whose means over the last three intervals are
  these values (error O(T³ q⃛1)); ``q1c`` (logged) is its value at t_k. Pointwise q1c(k) with q̈2c
  (the formula of 5.6) is off by Ks⁻¹Jm q⃛2 T/2 (1.2e-5 rad here, twice the boundary layer of joint 1),
  and a linear interpolation of pointwise values makes the observer track the chord, whose slope is q̇1
  half a sample earlier: a velocity error T q̈1/2 ≈ 0.03 rad/s at 2 ms on the SCARA square, three
  times λ11 = 0.01, i.e. the observer leaves its sliding surface (both measured).
* Between samples t_{k-1} -> t_k the observer ODE is integrated by ``substeps`` classical RK4 steps with
  that x1(t) and θ(t) = Ks q2(t) from the cubic Hermite of (q2, q̇2) at both ends. The estimate
  delivered at t_k therefore already uses the sample of t_k (no one-sample delay).
* sgn is replaced by a boundary-layer saturation sat(x̃1/φ) with φ = Λ1 τ_b (``layer_time`` τ_b):
  inside the layer the correction is linear with the same ratio Λ2 Λ1⁻¹, so the reduced dynamics (5.4.4)
  are unchanged, x̃1 stays within τ_b |x̃2| of the surface and the fast observer pole sits at -1/τ_b.
  Without it (``layer_time=0``: the literal sgn) an explicit integrator chatters: x̂1 by ~Λ1 h and x̂2
  by ~|Λ2| h per step (h = T/substeps), which at 2 ms and 4 substeps is ~5e-6 rad and ~0.01 rad/s on
  the SCARA, fed straight into θd and its derivative. The layer also makes the one-period map
  differentiable, which :func:`flexarm.analysis.sampled_stability` needs. Default τ_b = T/4 with
  4 substeps (h/τ_b = 1, well inside RK4's stability region together with Γ1).
* Compiled kernel (``native``, default: when :func:`flexarm.native.enabled`): ``update`` runs in C++
  (``flexarm.observers._native``, ``_sliding.cpp``) with the same arithmetic in the same order,
  bitwise identical to this module's Python path, which stays the reference. No matrix-vector product
  is formed (a BLAS product sums in an order, with FMA, that the C++ cannot reproduce): see the next item.
  The 4m evaluations of a sample sit at only 2m + 1 link positions x1(s_j) (RK4's stages 2 and 3 share
  their instant, as do stage 4 and the next step's stage 1), so the kernel runs Pinocchio's ABA and RNEA
  split at the configuration: the joint transforms once per position, the articulated-body inertias
  (ABA's backward pass over q, with U and D⁻¹) once per position and parameter set, and per evaluation
  only the velocity and torque passes, with the same statements as Pinocchio's so the same bits
  (``tests/test_native_observer.py``, every 1-DOF joint type). On the 7-DOF panda this took the compiled
  update from ~16 full ABA + RNEA pairs to ~9 configurations + 16 velocity passes, 2-3x cheaper.
* Generic over any URDF: every M⁻¹(·) is one ABA call (:meth:`flexarm.dynamics.ParameterizedDynamics.forward`)
  on a model whose inertias realise the (estimated) base parameters, never an explicit inverse. Λ2 sgn and β
  are combined into one ABA solve:
  x̂̇2 = Γ2 x̃1 + ABA(x1, x̂2, θ - Ks x1 - D x̂2 + (Q - D) w - C(x1, x̂2) w), w = Λ1 sat(x̃1/φ).
  Pinocchio's C is the Christoffel form, so Q(v, w) = C(q, v) w is symmetric and bilinear and
  C(v) v + C(v) w = c(v + w/2) - ¼ c(w) with the velocity product c(x) = C(q, x) x (a zero-gravity RNEA,
  :meth:`LinkModel.velocity_product`). Hence the same x̂̇2 (to round-off) without the Coriolis matrix:
  x̂̇2 = Γ2 x̃1 + ABA(x1, x̂2 + w/2, θ - Ks x1 + Q w - D(w + x̂2) + ¼ c(w)): one ABA and one RNEA per
  evaluation instead of the O(n²) Coriolis matrix and a product (a third less work on the 7-DOF panda).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import scipy.signal

from flexarm import native
from flexarm._ordered import dot_rows
from flexarm.errors import ConfigError
from flexarm.observers import _native
from flexarm.protocols import StateObserver
from flexarm.signals import Estimate, Measurement
from flexarm.validation import check_sample_time, per_joint


def _gain(value, model, name: str, *, positive: bool = True) -> np.ndarray:
    return per_joint(value, model.n, name, model.arm.joint_names, positive=positive)


class LinkModel:
    """The link subsystem M, C, G, D of a flexible-joint model for a parameter vector P1 = [π_b; D].

    π_b are the base parameters of ``model.arm.base_parameters(drop_zero=True)`` (for the thesis SCARA:
    ZZ1R = P1, MX2 = P3 / l1, ZZ2 = P2 of 5.7), D the link dampings: exactly the columns of
    ``model.link_regressor(..., drop_zero=True)``, so Y_d P1 and the dynamics below always agree.

    A base-parameter vector is realised by a full inertial vector π = π0 + K⁺(π_b - K π0) (π0 the model's
    own, K the base map; the dropped structural zeros stay zero), written into a private copy of the
    Pinocchio model. That π need not be physically consistent body by body (an estimate rarely is), but
    M, C, G depend on π only through π_b, and ABA is the exact block factorisation of M⁻¹ whenever M is
    positive definite, which is all that is needed. :meth:`check_positive` tests that on sample
    configurations.
    """

    def __init__(self, model, P=None):
        self.fj = model
        self.arm = model.arm
        self.base = model.arm.base_parameters(drop_zero=True)
        self.r = self.base.size
        self.n = model.n
        self._dynamics = self.arm.parameterized()  # M, C, G, ABA of these kinematics for the realised π
        self._pending = False  # a realised π not yet written into the Pinocchio model (see ``dynamics``)
        self._gravity = self._dynamics.model.gravity.copy()
        self._no_gravity = self._gravity.copy()
        self._no_gravity.linear = np.zeros(3)
        self._no_gravity.angular = np.zeros(3)
        self._zero = np.zeros(self.n)
        self._pi0 = np.array(self.arm.pi, dtype=float)
        self._Kpinv = np.linalg.pinv(self.base.K)
        self._Kpi0 = self.base.K @ self._pi0
        self._shape = (self.r + self.n,)
        self.P = None
        self.set(self.nominal() if P is None else P)

    @property
    def size(self) -> int:
        """Number of link parameters r + n: the r base parameters π_b and the n link dampings D."""
        return self.r + self.n

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the ``size`` entries of P1, in order: the base parameters', then ``D1`` .. ``Dn``."""
        return tuple(self.base.names) + tuple(f"D{i}" for i in range(1, self.n + 1))

    def nominal(self) -> np.ndarray:
        """P1 of the model itself: [π_b(model.arm.pi); model.link_damping]."""
        return np.concatenate([self.base.project(self._pi0), self.fj.link_damping])

    def set(self, P) -> None:
        """Realise P1 = [π_b; D]: π = π0 + K⁺(π_b - K π0) and D.

        Each row of the product K⁺(·) is summed left to right (``flexarm._ordered.dot_rows``, not BLAS's
        order): the compiled adaptive step of :class:`~flexarm.control.tracking.AdaptiveObserverTracking`
        realises its next P̂ in C++ the same way, bit for bit. A P equal to the current one is a no-op (an
        adaptive law calls this every sample).

        Parameters
        ----------
        P : (r + n,)
            Base parameters π_b [kg, kg m, kg m²] (in the order of ``names``), then the link dampings D
            [N m s/rad].

        Raises
        ------
        ConfigError
            P of another shape, or not finite.
        """
        P = np.asarray(P, dtype=float)
        if P.shape != self._shape or not np.isfinite(P).all():
            raise ConfigError(f"P has shape {P.shape}, expected ({self.size},) = {list(self.names)}; finite")
        if self.P is not None and not (P != self.P).any():  # (an adaptive law calls this every sample)
            return
        pi = self._pi0 + dot_rows(self._Kpinv, P[:self.r] - self._Kpi0)
        self.pi = pi  # the realised inertial vector (10 per body), what a compiled twin loads
        self._pending = True  # written into the Pinocchio model when the Python dynamics is next used
        self.P = P.copy()
        self.D = P[self.r:].copy()

    # ------------------------------------------------------------------ dynamics with these parameters
    # (RigidArm.parameterized: Pinocchio on a private model copy, fresh arrays)
    @property
    def dynamics(self):
        """The :class:`~flexarm.dynamics.ParameterizedDynamics` with the realised π of ``P`` (written
        into its model on first use after :meth:`set`: a law whose compiled kernel does the dynamics never
        pays for it)."""
        if self._pending:
            self._dynamics.set_inertial(self.pi)
            self._pending = False
        return self._dynamics

    def velocity_product(self, q, v) -> np.ndarray:
        """c(q, v) = C(q, v) v [N m], the velocity terms alone: RNEA(q, v, 0) with gravity switched off."""
        dyn = self.dynamics
        model = dyn.model
        model.gravity = self._no_gravity
        try:
            return dyn.inverse(q, v, self._zero)
        finally:
            model.gravity = self._gravity

    def forward(self, q, v, tau) -> np.ndarray:
        """M⁻¹(τ - C(q, v) v - G - D v) by ABA."""
        return self.dynamics.forward(q, v, tau - self.D * v)

    def slotine_li(self, q, v, a, v_ref) -> np.ndarray:
        """M a + C(q, v) v_ref + G + D v_ref = Y_d P1 (the regressor's Slotine-Li form) without forming
        Y_d. Pinocchio's C is the Christoffel form, so C(q, v) v_ref is symmetric and bilinear (the term Y_d's
        polarisation builds) and M a + C(q, v) v_ref + G = RNEA(q, (v + v_ref)/2, a) - c(q, (v - v_ref)/2) with the
        velocity product c (:meth:`velocity_product`): two RNEA passes, no Coriolis matrix, no matrix-vector
        product (the compiled tracking kernel does the same)."""
        return (self.dynamics.inverse(q, 0.5 * (v + v_ref), a) - self.velocity_product(q, 0.5 * (v - v_ref))) \
            + self.D * v_ref

    def coriolis(self, q, v) -> np.ndarray:
        """C(q, v) (n, n) with these parameters."""
        return self.dynamics.coriolis(q, v)

    def mass(self, q) -> np.ndarray:
        """M(q) (the pin 4 binding of crba returns it symmetric, both triangles filled)."""
        return self.dynamics.mass(q)

    def gravity(self, q) -> np.ndarray:
        """G(q) (n,) [N m] with these parameters."""
        return self.dynamics.gravity(q)

    def check_positive(self, qs) -> float:
        """Smallest eigenvalue of M over the configurations ``qs`` (must be > 0)."""
        return min(float(np.linalg.eigvalsh(self.mass(q)).min()) for q in qs)


class SlidingObserver(StateObserver):
    """Sliding observer (5.4.2) with Λ2 of (5.4.7), motor measurements only (see the module docstring).

    Parameters
    ----------
    model : FlexibleJointArm
        The model the observer is built from (Ks, Jm, Dm: A5.3; link side: A5.4).
    Q, lambda1, gamma1, gamma2 : float, (n,) or diagonal
        Q of (5.4.4)/(5.4.7) [N m s/rad], Λ1 [rad/s], Γ1 [1/s], Γ2 [1/s²]; 5.7: Q = 30, Λ1 = (0.01, 0.1),
        Γ1 = 200, Γ2 = 100.
    sample_time : float
        Interval T [s] between calls (the observer integrates over T each sample).
    P : (r + n,), optional
        Link parameters P1 = [π_b; D] used in β and M⁻¹ (default: the model's).
    substeps : int
        RK4 steps per sample.
    layer_time : float, optional
        Boundary-layer time constant τ_b [s] (φ = Λ1 τ_b); default T / 4; 0 gives the literal sgn.
    x1_offset, x2_offset : (n,), optional
        Initial estimation errors x̂(0) = x(0) - offset, to show the reaching phase.
    torque_filter : LowPass, optional
        Low-pass the spring-torque estimate τ̂s = u - Jm q̈2c - Dm q̇2 (interval means) before
        q1c = q2 - Ks⁻¹τ̂s. This filters the noisy computed acceleration *together with* the torque it
        must cancel, so the filter's lag acts on the (slow, physical) spring torque only; a filter on q̈2c
        alone (the sensors' ``filters={"a2": ...}``) lags q̈2c behind the held u and destabilises the loop.
    native : bool
        Run ``update`` in the compiled kernel (``flexarm.observers._native``; bitwise identical to the
        Python path). True (default): when :func:`flexarm.native.enabled` (``FLEXARM_NATIVE`` not 0) and
        the kernel builds (else one warning and the Python path); False: always the Python path. Decided at
        each ``reset``, where the kernel is built (the attribute ``native`` may be changed before it), or at the
        first compiled ``update`` of an observer not reset since its construction or copy.
        Subclasses that override ``rhs``, ``injection`` or ``extra_acceleration`` run the Python path.
    """

    measures = frozenset({"q2", "v2", "a2"})

    @classmethod
    def default(cls, model, *, sample_time, reference, bandwidth=None, **options):
        """The observer with Q, Λ1, Γ1, Γ2 derived from the model, T and the reference
        (:func:`flexarm.observers.defaults.observer_gains`: Q = ω_o M_ii with ω_o = bandwidth/2, Λ1 = 10 % of
        each joint's peak reference speed, Γ1 = 0.4/T, Γ2 = (0.02/T)², the 5.7 values at 2 ms).

        Parameters
        ----------
        model : FlexibleJointArm
        sample_time : float
            T [s].
        reference : Reference
            The motion the observer will see.
        bandwidth : float, optional
            ω_b [rad/s] of the law it serves (None: 0.5/T).
        **options
            Further constructor arguments (``P``, ``substeps``, ``torque_filter``, ``rho`` for the robust one, ...).
        """
        from flexarm.observers.defaults import observer_gains

        gains = observer_gains(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth)
        return cls(model, sample_time=sample_time, **gains, **options)

    def __init__(self, model, Q=30.0, lambda1=(0.01, 0.1), gamma1=200.0, gamma2=100.0, *, sample_time=0.002,
                 P=None, substeps: int = 4, layer_time=None, x1_offset=None, x2_offset=None, torque_filter=None,
                 native: bool = True):
        self.model = model
        n = self.n = model.n
        self.Q = _gain(Q, model, "Q")
        self.L1 = _gain(lambda1, model, "lambda1")
        self.G1 = _gain(gamma1, model, "gamma1", positive=False)
        self.G2 = _gain(gamma2, model, "gamma2", positive=False)
        self.T = check_sample_time(sample_time)
        if int(substeps) != substeps or substeps < 1:
            raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
        self.m = int(substeps)
        sj = np.arange(2 * self.m + 1) / (2 * self.m)  # RK4 instants over one sample, in units of T
        self._hermite = np.stack([2 * sj**3 - 3 * sj**2 + 1, sj**3 - 2 * sj**2 + sj, -2 * sj**3 + 3 * sj**2,
                                  sj**3 - sj**2], axis=1)  # h00, h10, h01, h11
        self._quadratic = np.stack([np.ones_like(sj), sj - 1.0, (sj - 1.0) ** 2], axis=1)
        # per instant: τ = s - 1, τ², h00, h10, h01, h11 (x1 = (a + τ b) + τ² c; the compiled kernel's table too)
        self._coef = np.ascontiguousarray(np.column_stack([self._quadratic[:, 1:], self._hermite]))
        tau_b = self.T / 4 if layer_time is None else layer_time
        if not (np.isfinite(tau_b) and tau_b >= 0):
            raise ConfigError(f"layer_time must be finite and >= 0 [s], got {layer_time!r}")
        self.layer_time = float(tau_b)
        self.phi = self.L1 * self.layer_time
        self._slope = self.L1 / self.phi if self.layer_time > 0 else None  # Λ1/φ = 1/τ_b
        self.links = LinkModel(model, P)
        self.Ks, self.Jm, self.Dm = model.stiffness, model.rotor_inertia, model.motor_damping
        self.x1_offset = np.zeros(n) if x1_offset is None else np.asarray(x1_offset, dtype=float)
        self.x2_offset = np.zeros(n) if x2_offset is None else np.asarray(x2_offset, dtype=float)
        for label, arr in (("x1_offset", self.x1_offset), ("x2_offset", self.x2_offset)):
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ConfigError(f"{label} must be a finite ({n},) vector, got shape {arr.shape}")
        self.torque_filter = torque_filter
        self._sos = None if torque_filter is None else torque_filter.sos()
        self._zi = None if torque_filter is None else np.zeros((self._sos.shape[0], 2, n))
        self._init = False
        self.x1_hat = np.zeros(n)
        self.x2_hat = np.zeros(n)
        self._prev = np.zeros(4 * n)  # q2, v2 of the previous sample, q1 averages over the last two intervals
        self.u_prev = np.zeros(n)
        self.q1c = np.zeros(n)
        self.evaluations = 0
        if not isinstance(native, (bool, np.bool_)):
            raise ConfigError(f"native must be True or False, got {native!r}")
        self.native = bool(native)
        self._twin = None
        self._twin_decided = False

    # ------------------------------------------------------------------ pieces
    def link_position(self, y: Measurement, u_held) -> np.ndarray:
        """q1c = q2 + Ks⁻¹(Jm q̈2c + Dm q̇2 - u) (5.2.5)/(5.6)."""
        return self.model.link_position_from_motor(y.q2, y.v2, y.a2, u_held)

    def injection(self, x1_tilde) -> np.ndarray:
        """w = Λ1 sgn(x̃1), or Λ1 sat(x̃1/φ) inside the boundary layer."""
        if self.layer_time == 0.0:
            return self.L1 * np.sign(x1_tilde)
        return np.minimum(np.maximum(self._slope * x1_tilde, -self.L1), self.L1)  # Λ1 sat(x̃1/φ), slope Λ1/φ

    def extra_acceleration(self, x1, x2h, theta, w):
        """Hook for the robust compensation t of (5.5.1); None (no term) here."""
        return None

    def rhs(self, x1, theta, x1h, x2h):
        """(x̂̇1, x̂̇2) of (5.4.2) with Λ2 of (5.4.7):

            x̂̇1 = Γ1 x̃1 + w + x̂2,   x̂̇2 = Γ2 x̃1 + M̂⁻¹(θ - Ks x1 - Ĉ(x1, x̂2) x̂2 - Ĝ - D̂ x̂̇1' + (Q - Ĉ) w),

        with x̃1 = x1 - x̂1, w the injection and x̂̇1' = w + x̂2: β + M⁻¹θ + Λ2 w in one ABA, evaluated as
        Γ2 x̃1 + ABA(x1, x̂2 + w/2, θ - Ks x1 + Q w - D̂ x̂̇1' + ¼ ĉ(x1, w)) (module docstring)."""
        lm = self.links
        xt = x1 - x1h
        w = self.injection(xt)
        wv = w + x2h
        tau = (((theta - self.Ks * x1) + self.Q * w) - lm.D * wv) + 0.25 * lm.velocity_product(x1, w)
        self.evaluations += 1
        dx2 = self.G2 * xt + lm.dynamics.forward(x1, x2h + 0.5 * w, tau)
        extra = self.extra_acceleration(x1, x2h, theta, w)
        return self.G1 * xt + wv, dx2 if extra is None else dx2 + extra

    def _initialise(self, y: Measurement) -> None:
        """x̂1(0): link position at rest consistent with q2 (q1 = q2 - Ks⁻¹ G(q1), fixed point), x̂2(0) = q̇2."""
        q1 = np.array(y.q2, dtype=float)
        for _ in range(20):
            q1 = y.q2 - self.links.gravity(q1) / self.Ks
        self.q1c = q1
        self.x1_hat = q1 - self.x1_offset
        self.x2_hat = np.array(y.v2, dtype=float) - self.x2_offset
        v2 = np.asarray(y.v2, dtype=float)
        self._prev = np.concatenate([y.q2, v2, q1 - 1.5 * self.T * v2, q1 - 0.5 * self.T * v2])
        if self._sos is not None:  # start at rest at the static spring torque Ks (q2 - q1)
            self._zi = scipy.signal.sosfilt_zi(self._sos)[:, :, None] * (self.Ks * (y.q2 - q1))[None, None, :]
        self._init = True

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget the run: the next ``update`` initialises x̂ from its motor sample. Whether the compiled kernel
        is used (see ``native``) is decided again here, and the kernel built now rather than at the first
        compiled sample (~3 ms on a 7-DOF arm, three periods at 1 kHz)."""
        self._init = False
        self._twin_decided = False
        self._kernel()

    #: the ``extra_acceleration`` methods the compiled kernel reproduces (RobustSlidingObserver adds its own)
    _COMPILED_EXTRAS: ClassVar[set] = set()

    def _kernel(self):
        """The compiled twin to use (parameters synced with ``self.links``), or None for the Python path."""
        if not self._twin_decided:
            self._twin_decided = True
            self._twin = None
            cls = type(self)
            if (self.native and native.enabled() and cls.rhs is SlidingObserver.rhs
                    and cls.injection is SlidingObserver.injection and cls.extra_acceleration in self._COMPILED_EXTRAS
                    and _native.supports(self.links)):
                self._twin = _native.twin(_native.ObserverTwin, self)
        twin = self._twin
        if twin is not None:
            twin.sync(self.links)
        return twin

    def __getstate__(self):
        """Copies and pickles leave the compiled twin behind (the copy builds its own when it runs) and own their
        memory and estimate (a compiled law sample advances them in place: views of its kept results)."""
        state = self.__dict__.copy()
        state["_twin"], state["_twin_decided"] = None, False
        for key in ("x1_hat", "x2_hat", "_prev", "q1c"):
            state[key] = np.array(state[key])
        return state

    def _filtered_spring_torque(self, y: Measurement):
        """The low-passed mean spring torque τ̂s = u - Jm q̈2c - Dm q̇2 (5.2.5) of this interval (advancing the
        filter), or None without ``torque_filter`` (then ``update`` computes it unfiltered)."""
        if self._sos is None:
            return None
        n, T = self.n, self.T
        q20 = self._prev[:n]
        tau_s = self.u_prev - self.Jm * y.a2 - self.Dm * (y.q2 - q20) / T
        out, self._zi = scipy.signal.sosfilt(self._sos, tau_s[None, :], axis=0, zi=self._zi)
        return out[0]

    def update(self, t: float, y: Measurement, u) -> Estimate:
        """Advance the observer from the previous sample to this one (:class:`flexarm.protocols.StateObserver`).

        Parameters
        ----------
        t : float
            Time t_k [s] of the motor sample ``y``.
        y : Measurement
            The sample at t_k; only its motor side is read: ``q2`` [rad], ``v2`` [rad/s] and the sensors'
            motor acceleration ``a2`` = q̈2c [rad/s²], each (n,). The first sample after ``reset`` only
            initialises x̂ (x̂1 the rest position consistent with ``q2``, x̂2 = ``v2``).
        u : (n,)
            The torque held over [t_{k-1}, t_k) [N m] (u(k-1); ignored at the first sample after ``reset``):
            the torque the motor equation (5.2.5) holds with over the interval the sensors' q̈2c spans.

        Returns
        -------
        Estimate
            x̂1 = q̂1, x̂2 = q̂̇1 at t_k (data up to t_k), with ``extra["q1c"]``.
        """
        self.u_prev = np.array(u, dtype=float)
        if not self._init:
            self._initialise(y)
            return Estimate(self.x1_hat.copy(), self.x2_hat.copy(), {"q1c": self.q1c.copy()})
        n, T, m = self.n, self.T, self.m
        q20, v20, A1, A2 = (self._prev[i * n:(i + 1) * n] for i in range(4))
        q21, v21 = y.q2, y.v2
        # interval averages over [t_{k-1}, t_k]: the motor equation with the held u(k-1) holds exactly on
        # average, with the mean acceleration = the backward difference a2 and the mean velocity the chord
        tau_s = self._filtered_spring_torque(y)
        twin = self._kernel()
        if twin is not None:  # the same arithmetic as below, compiled
            prev, x1h, x2h, q1c, count = twin.update(self._prev, q21, v21, y.a2, self.u_prev, tau_s, self.x1_hat,
                                                     self.x2_hat)
            self.evaluations += count
            if twin.robust:
                self.last_zeta = twin.last_zeta
            self.x1_hat, self.x2_hat, self.q1c, self._prev = x1h, x2h, q1c, prev
            return Estimate(x1h.copy(), x2h.copy(), {"q1c": q1c.copy()})
        avg_q2 = 0.5 * (q20 + q21) + T * (v20 - v21) / 12.0  # exact for the cubic Hermite q2
        if tau_s is None:
            tau_s = self.u_prev - self.Jm * y.a2 - self.Dm * (q21 - q20) / T  # mean spring torque (5.2.5)
        A3 = avg_q2 - tau_s / self.Ks
        # quadratic p(τ) (τ = (t - t_k)/T) with the last three interval averages A1, A2, A3
        c = 0.5 * ((A3 - A2) - (A2 - A1))
        b = (A3 - A2) + 2.0 * c
        a = A3 + 0.5 * b - c / 3.0
        q1c = a
        # the inputs at the 2m + 1 RK4 instants s_j = j / 2m of [t_{k-1}, t_k], all at once:
        # x1 = p(s - 1) = a + b τ + c τ² (τ = s - 1), θ = Ks q2 with q2 the cubic Hermite of (q2, T q̇2)
        # (elementwise, in the compiled kernel's order)
        C = self._coef
        X1 = (a + C[:, 0:1] * b) + C[:, 1:2] * c
        TH = self.Ks * (((C[:, 2:3] * q20 + C[:, 3:4] * (T * v20)) + C[:, 4:5] * q21) + C[:, 5:6] * (T * v21))
        x1h, x2h = self.x1_hat, self.x2_hat
        h = T / m
        for i in range(m):
            j = 2 * i  # instants j (start), j + 1 (middle), j + 2 (end) of RK4 step i
            k1 = self.rhs(X1[j], TH[j], x1h, x2h)
            k2 = self.rhs(X1[j + 1], TH[j + 1], x1h + 0.5 * h * k1[0], x2h + 0.5 * h * k1[1])
            k3 = self.rhs(X1[j + 1], TH[j + 1], x1h + 0.5 * h * k2[0], x2h + 0.5 * h * k2[1])
            k4 = self.rhs(X1[j + 2], TH[j + 2], x1h + h * k3[0], x2h + h * k3[1])
            x1h = x1h + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            x2h = x2h + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.x1_hat, self.x2_hat, self.q1c = x1h, x2h, q1c
        self._prev = np.concatenate([q21, v21, A2, A3])
        return Estimate(x1h.copy(), x2h.copy(), {"q1c": q1c.copy()})

    def sliding_bound(self) -> np.ndarray:
        """|x̃2i| < λ1i on the sliding surface (Remark 5.4.1)."""
        return self.L1.copy()

    def velocity_error_surrogate(self) -> np.ndarray:
        """The measurable stand-in for x̃2 on the sliding surface: w = Λ1 sat(x̃1/φ) with x̃1 = q1c - x̂1
        (its equivalent value equals x̃2 there, Remark 5.4.1)."""
        return self.injection(self.q1c - self.x1_hat)

    # ------------------------------------------------------------------ memory (sampled-data check)
    def memory(self) -> np.ndarray:
        """(x̂1, x̂2, the previous motor sample and q1 interval means, the torque filter's state): what the
        next ``update`` starts from (the held torque is an input of ``update``, not memory)."""
        parts = [self.x1_hat, self.x2_hat, self._prev]
        if self._zi is not None:
            parts.append(self._zi.ravel())
        return np.concatenate(parts)

    def set_memory(self, z) -> None:
        """Restore :meth:`memory`."""
        n = self.n
        z = np.asarray(z, dtype=float)
        self.x1_hat, self.x2_hat = z[:n].copy(), z[n:2 * n].copy()
        self._prev = z[2 * n:6 * n].copy()
        if self._zi is not None:
            self._zi = z[6 * n:6 * n + self._zi.size].reshape(self._zi.shape).copy()
        self._init = True


SlidingObserver._COMPILED_EXTRAS.add(SlidingObserver.extra_acceleration)
