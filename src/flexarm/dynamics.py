"""The rigid-body side of a flexible-joint arm: ``RigidArm`` over one Pinocchio model.

Link equation (2.2.5) without the spring: ``M(q) q̈ + C(q, q̇) q̇ + G(q) + D q̇ = τ``.

* ``M`` is the joint-space inertia (CRBA), symmetric positive definite.
* ``C`` is Pinocchio's ``computeCoriolisMatrix``: the Christoffel form (2.3.1), so Ṁ - 2C is skew
  (property P1) and ``C(q, x) y = C(q, y) x`` (property P2).
* ``G`` is the generalised gravity, ``D`` the link viscous damping (from the URDF's
  ``<dynamics damping>`` unless given).
* ``regressor(q, v, a)`` gives Y with ``M a + C(q, v) v + G = Y π`` (P5; π holds 10 inertial parameters
  per body, Pinocchio's order m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz about the joint frame);
  ``regressor(q, v, a_r, v_ref=v_r)`` is the Slotine-Li regressor ``M a_r + C(q, v) v_r + G``.

Coordinates: ``q`` is always the vector of joint coordinates, shape ``(n,)`` with ``n = model.nv``
(angles in rad for revolute and continuous joints, metres for prismatic ones). For continuous
(unbounded) joints Pinocchio stores (cos, sin) pairs, so ``model.nq > n``; :meth:`RigidArm.config`
builds that Pinocchio configuration internally and every method takes plain angles.

Shapes and finiteness are checked on every call (cheaply: a NaN or inf joint vector is a
:class:`~flexarm.errors.NonFiniteError` naming the argument and the joint; complex or boolean values a
ConfigError). The simulator's compiled and lean vector fields call Pinocchio directly, unchecked.
Pinocchio 4's bindings return fresh arrays (not views of ``data``), so the results are not copied
again (tests/test_dynamics.py checks that they stay independent).
"""

from __future__ import annotations

import functools
import math
import re
import warnings
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from flexarm.errors import ConfigError, NonFiniteError

#: Names of the 10 dynamic parameters of one body, in Pinocchio's order.
PARAMETER_KINDS = ("M", "MX", "MY", "MZ", "XX", "XY", "YY", "XZ", "YZ", "ZZ")
# Preference when choosing which parameter of a dependent group stays (lead) in the base set:
# rotational inertias about the axis first, then first moments, masses last (Khalil-style names).
_LEAD_PREFERENCE = ("ZZ", "XX", "YY", "XY", "XZ", "YZ", "MX", "MY", "MZ", "M")

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_CONTINUOUS = {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}


def _joint_kind(shortname: str) -> str | None:
    if shortname in _REVOLUTE:
        return "revolute"
    if shortname in _CONTINUOUS:
        return "continuous"
    if shortname in _PRISMATIC:
        return "prismatic"
    return None


_isfinite = math.isfinite
#: RigidArm -> (its model with gravity off, data) for :meth:`RigidArm.velocity_regressor`
_GRAVITY_FREE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def real_array(x, name: str) -> np.ndarray:
    """``x`` as a float64 array (any shape); ConfigError naming ``name`` for complex, boolean, text or other
    non-numeric values (``np.asarray(x, dtype=float)`` would drop an imaginary part with only a warning)."""
    raw = x if isinstance(x, np.ndarray) else np.asarray(x)
    kind = raw.dtype.kind
    if kind in "fiu":
        return raw.astype(np.float64, copy=False)
    what = {"c": "complex", "b": "boolean", "U": "text", "S": "bytes"}.get(kind)
    if what is None and kind == "O":  # e.g. a list mixing numbers and arrays, Decimal, Fraction
        if any(isinstance(v, (complex, np.complexfloating)) for v in raw.ravel()):
            what = "complex"
        else:
            try:
                return raw.astype(np.float64)
            except (TypeError, ValueError):
                what = "non-numeric"
    raise ConfigError(f"{name} must be real numbers, got {what or raw.dtype} values: {x!r}")


def finite(x: np.ndarray, name: str, labels: Sequence[str] | None = None) -> np.ndarray:
    """``x`` (a float64 array) itself if every entry is finite, else a :class:`NonFiniteError` (a ConfigError)
    naming ``name``, the first bad entry's label (e.g. the joint) and its value."""
    ok = np.isfinite(x)
    if ok.all():
        return x
    i = int(np.flatnonzero(~ok.ravel())[0])
    where = f"joint {labels[i]!r}" if labels is not None and x.ndim == 1 and i < len(labels) else f"entry {i}"
    raise NonFiniteError(f"{name} must be finite: {where} is {x.ravel()[i]}", name=name, index=i)


@dataclass(frozen=True)
class BaseParameters:
    """Identifiable (base) inertial parameters of an arm.

    ``π_b = K π`` and ``Y π = Y_b π_b`` with ``Y_b = Y[:, columns]`` for every π whose structurally
    zero entries (``dropped``) are zero.

    Attributes
    ----------
    names : tuple of str
        One name per base parameter: the lead parameter (e.g. ``"ZZ1"``), suffixed ``R`` when other
        parameters are regrouped into it (``"ZZ1R"``).
    columns : ndarray of int, shape (r,)
        Columns of the full regressor that form the base regressor.
    K : ndarray, shape (r, p)
        Linear map from the full parameter vector π (p = 10 × bodies) to π_b.
    dropped : ndarray of int
        Parameters treated as structurally zero (only with ``drop_zero``/``structural_zeros``).
    combinations : tuple of str
        Human-readable ``π_b`` definitions, e.g. ``"ZZ1 + 0.189225*M2"``.
    """

    names: tuple[str, ...]
    columns: np.ndarray
    K: np.ndarray
    dropped: np.ndarray
    combinations: tuple[str, ...]

    @property
    def size(self) -> int:
        """r, the number of base parameters."""
        return len(self.names)

    def project(self, pi: np.ndarray) -> np.ndarray:
        """π (p,) -> π_b (r,)."""
        return self.K @ pi

    def reduce(self, Y: np.ndarray) -> np.ndarray:
        """Full regressor (n, p) -> base regressor (n, r)."""
        return Y[:, self.columns]


@dataclass(frozen=True)
class SelfDistance:
    """What :meth:`RigidArm.self_collision_distance` found at P configurations.

    Attributes
    ----------
    minimum : ndarray, shape (P,)
        Smallest signed distance [m] between the collision hulls of non-adjacent links (< 0: overlap).
    pair : tuple of (str, str), length P
        The links attaining ``minimum`` at each configuration.
    distances : ndarray, shape (P, K)
        Every checked pair's distance [m].
    pairs : tuple of (str, str), length K
        The checked pairs (:attr:`RigidArm.self_collision_pairs`).
    single : bool
        True when one configuration (n,) was given.
    """

    minimum: np.ndarray
    pair: tuple
    distances: np.ndarray
    pairs: tuple
    single: bool = False


_SENSOR_WORDS = frozenset({"camera", "cam", "optical", "sensor", "imu", "lidar", "laser", "depth", "infra", "rgb",
                           "realsense", "kinect", "mount", "bracket", "screw", "finger", "knuckle", "jaw", "pad"})
_TOOL_WORDS = frozenset({"tcp", "ee", "eef", "endeffector", "tool", "flange", "grasp", "tip"})


def _words(name: str) -> list[str]:
    return re.findall(r"[a-z]+", name.lower())


def _is_sensor(name: str) -> bool:
    return bool(_SENSOR_WORDS.intersection(_words(name)))


def _is_tool(name: str) -> bool:
    words = _words(name)
    return bool(_TOOL_WORDS.intersection(words)) or "end_effector" in "_".join(words)


def tip_frame(model: pin.Model) -> int:
    """The default end-effector frame: the tip of the chain of moving joints.

    The *tip joint* is the deepest moving joint without moving children (the last one on ties). Among the
    body/operational frames rigidly fixed on its child link, frames named like a sensor, camera or gripper
    part (``camera``, ``optical``, ``imu``, ``mount``, ``finger``, ``jaw``, ...) are skipped; a frame named
    like a tool point (``tcp``, ``ee``, ``eef``, ``end_effector``, ``tool``, ``flange``, ``grasp``, ``tip``)
    wins, the one farthest down the fixed chain first; without one, the end of the unbranched chain of
    fixed frames from the tip link (a camera hanging on an earlier link is never chosen).

    Parameters
    ----------
    model : pinocchio.Model
        A fixed-base model with at least one moving joint.

    Returns
    -------
    int
        The frame id.
    """
    parents = list(model.parents)
    has_child = {parents[j] for j in range(1, model.njoints)}
    depth = [0] * model.njoints
    for j in range(1, model.njoints):
        depth[j] = depth[parents[j]] + 1
    leaves = [j for j in range(1, model.njoints) if j not in has_child] or [model.njoints - 1]
    tip = max(leaves, key=lambda j: (depth[j], j))
    kinds = (pin.FrameType.BODY, pin.FrameType.OP_FRAME)
    on_tip = [i for i, f in enumerate(model.frames) if f.parentJoint == tip]
    fdepth: dict[int, int] = {}
    for i in on_tip:  # frames are stored parents first
        parent = model.frames[i].parentFrame
        fdepth[i] = fdepth[parent] + 1 if parent in fdepth else 0
    usable = [i for i in on_tip if model.frames[i].type in kinds and not _is_sensor(model.frames[i].name)]
    tools = [i for i in usable if _is_tool(model.frames[i].name)]
    if tools:
        return max(tools, key=lambda i: (fdepth[i], i))
    if not usable:
        return on_tip[-1]

    def nearest_usable_ancestor(i: int) -> int | None:
        k, seen = model.frames[i].parentFrame, {i}
        while k in fdepth and k not in seen:  # a reduced model may leave a frame that is its own parent
            if k in usable:
                return k
            seen.add(k)
            k = model.frames[k].parentFrame
        return None

    above = {i: nearest_usable_ancestor(i) for i in usable}
    current = min(usable, key=lambda i: (fdepth[i], i))  # the tip link's own body frame
    while True:
        below = [i for i in usable if above[i] == current]
        if len(below) != 1:
            return current
        current = below[0]


class RigidArm:
    """A fixed-base serial or tree arm with 1-DOF joints, wrapping one ``pin.Model``/``pin.Data``.

    Parameters
    ----------
    model : pinocchio.Model
        Fixed-base model whose joints are all revolute, continuous or prismatic (1 DOF each).
    name : str, optional
        Display name.
    ee_frame : str, optional
        End-effector frame for Cartesian quantities; default: :func:`tip_frame` (the tip of the chain of
        moving joints, not a sensor or camera frame).
    damping : float or array_like (n,), optional
        Link viscous damping D [N m s/rad]; default: the model's (URDF ``<dynamics damping>``).
    geometry : callable, optional
        ``() -> (visual GeometryModel, collision GeometryModel)``, called once on first use.
    source : str, optional
        Where the model came from (a path or robot name; set by :func:`flexarm.load`).
    """

    def __init__(self, model: pin.Model, *, name: str | None = None, ee_frame: str | None = None,
                 damping=None, geometry: Callable[[], tuple] | None = None, source: str | None = None):
        kinds = []
        for j in range(1, model.njoints):
            short = model.joints[j].shortname()
            kind = _joint_kind(short)
            if kind is None:
                raise ConfigError(
                    f"joint {model.names[j]!r} is a {short} with {model.joints[j].nv} DOF: flexarm needs a "
                    "fixed-base arm whose joints are revolute, continuous or prismatic (is this a "
                    "floating-base model?)"
                )
            kinds.append(kind)
        if model.nv == 0:
            raise ConfigError(f"model {model.name!r} has no moving joint")
        self.model = model
        self.data = model.createData()
        self.name = name or model.name
        self.source = source
        self.n = model.nv
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.joint_kinds: tuple[str, ...] = tuple(kinds)
        self._shape = (self.n,)
        unb = [j for j in range(1, model.njoints) if kinds[j - 1] == "continuous"]
        self._continuous = bool(unb)
        if unb:
            plain = [j for j in range(1, model.njoints) if kinds[j - 1] != "continuous"]
            self._q_plain = np.array([model.idx_qs[j] for j in plain], dtype=int)
            self._v_plain = np.array([model.idx_vs[j] for j in plain], dtype=int)
            self._q_cos = np.array([model.idx_qs[j] for j in unb], dtype=int)
            self._v_unb = np.array([model.idx_vs[j] for j in unb], dtype=int)
        self.damping = self._damping(damping)
        self._ee = self._frame_id(ee_frame) if ee_frame else self._default_ee()
        self.ee_frame = model.frames[self._ee].name
        self._geometry_factory = geometry
        #: What :func:`flexarm.urdf.load` decided on its own (mimic joints locked, frame chosen, geometry left out).
        self.load_notices: tuple[str, ...] = ()
        #: Links drawn as stand-in shapes because their mesh files were missing.
        self.placeholder_links: tuple[str, ...] = ()
        #: Links whose collision mesh files were missing (left out of ``collision_model``).
        self.missing_collision_links: tuple[str, ...] = ()
        self.pi = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)])
        self.parameter_names = tuple(f"{k}{j}" for j in range(1, model.njoints) for k in PARAMETER_KINDS)
        self._check_mass()

    # ----------------------------------------------------------------- construction helpers
    def _damping(self, damping) -> np.ndarray:
        if damping is None:  # the model's (URDF) damping is checked too: a model may come from outside load()
            damping = np.array(self.model.damping, dtype=float)
        d = np.broadcast_to(np.asarray(damping, dtype=float), self._shape).copy() if np.ndim(damping) == 0 \
            else np.array(damping, dtype=float)  # a copy: the caller's array must not alias the arm's D
        if d.shape != self._shape:
            raise ConfigError(f"damping has shape {d.shape}, expected ({self.n},) or a scalar")
        for i, val in enumerate(d):
            if not np.isfinite(val) or val < 0:
                raise ConfigError(f"damping of joint {self.joint_names[i]!r} is {val}; it must be finite and >= 0")
        return d

    def _default_ee(self) -> int:
        return tip_frame(self.model)

    @property
    def ee_frame_id(self) -> int:
        """Pinocchio frame index of the end-effector frame ``ee_frame`` (for batched kinematics)."""
        return self._ee

    def _frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise ConfigError(f"frame {frame!r} does not exist in {self.name!r}; frames: {names}")
        if self.model.existFrame(frame, pin.BODY):
            return self.model.getFrameId(frame, pin.BODY)
        return next(i for i, f in enumerate(self.model.frames) if f.name == frame)

    def _check_mass(self) -> None:
        """M(q) must be positive definite: every joint must move some mass."""
        rng = np.random.default_rng(12345)
        for q in (self.neutral(), self.random_configuration(rng)):
            M = self.M(q)
            if not np.all(np.isfinite(M)):  # np.linalg.cholesky does not raise on NaN
                raise ConfigError(f"{self.name}: M(q) is not finite: the model's inertial parameters are not finite")
            try:
                np.linalg.cholesky(M)
            except np.linalg.LinAlgError:
                diag = np.diag(M)
                bad = [self.joint_names[i] for i in range(self.n) if diag[i] <= 1e-12 * max(diag.max(), 1e-300)]
                which = f"joint(s) {bad} move(s) no mass" if bad else "the inertia matrix is singular"
                raise ConfigError(
                    f"{self.name}: M(q) is not positive definite ({which}): a link moved by a joint has "
                    "non-positive mass or inertia"
                ) from None

    # ----------------------------------------------------------------- coordinates
    def check(self, x, name: str = "q") -> np.ndarray:
        """``x`` as a finite float64 array of shape (n,), or a ConfigError naming ``name`` (and the joint).

        Refused: a wrong shape, a NaN or infinite entry, complex, boolean or non-numeric values. Every
        public method of the arm (M, C, G, nle, dynamics, regressors, kinematics) checks its joint vectors
        here; on a float64 array of the right shape the finiteness test is one sum of Python floats (finite
        iff every entry is, unless it overflows, which the exact test then decides; no numpy warning), about
        1 µs per call on panda."""
        if type(x) is np.ndarray and x.shape == self._shape and x.dtype == np.float64:
            if _isfinite(sum(x.tolist())):  # every entry finite (a sum that overflows is decided below)
                return x
            return finite(x, name, self.joint_names)
        arr = real_array(x, name)
        if arr.shape != self._shape:
            hint = ""
            if self._continuous and arr.shape == (self.model.nq,):
                hint = " (this looks like Pinocchio's cos/sin configuration: pass joint angles, see arm.angles())"
            raise ConfigError(
                f"{name} has shape {arr.shape}, expected ({self.n},) for the joints of {self.name!r}{hint}"
            )
        return finite(arr, name, self.joint_names)

    def config(self, q) -> np.ndarray:
        """Joint coordinates (n,) -> Pinocchio configuration (nq,) (cos/sin for continuous joints)."""
        q = self.check(q)
        if not self._continuous:
            return q
        out = np.empty(self.model.nq)
        out[self._q_plain] = q[self._v_plain]
        out[self._q_cos] = np.cos(q[self._v_unb])
        out[self._q_cos + 1] = np.sin(q[self._v_unb])
        return out

    def angles(self, q_pin) -> np.ndarray:
        """Pinocchio configuration (nq,) -> joint coordinates (n,) (continuous angles in (-π, π])."""
        q_pin = np.asarray(q_pin, dtype=float)
        if q_pin.shape != (self.model.nq,):
            raise ConfigError(f"q_pin has shape {q_pin.shape}, expected ({self.model.nq},)")
        if not self._continuous:
            return q_pin.copy()
        out = np.empty(self.n)
        out[self._v_plain] = q_pin[self._q_plain]
        out[self._v_unb] = np.arctan2(q_pin[self._q_cos + 1], q_pin[self._q_cos])
        return out

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower (n,), upper (n,)) joint limits; ±inf for continuous joints."""
        lo, hi = np.full(self.n, -np.inf), np.full(self.n, np.inf)
        for j in range(1, self.model.njoints):
            if self.joint_kinds[j - 1] != "continuous":
                iq, iv = self.model.idx_qs[j], self.model.idx_vs[j]
                lo[iv], hi[iv] = self.model.lowerPositionLimit[iq], self.model.upperPositionLimit[iq]
        return lo, hi

    def neutral(self) -> np.ndarray:
        """Pinocchio's neutral configuration as joint coordinates (n,)."""
        return self.angles(pin.neutral(self.model))

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform inside finite joint limits, in [-π, π] where a limit is missing, infinite or empty.

        An empty range (``upper <= lower``, e.g. the ``lower="0" upper="0"`` that CAD exporters write for
        "no limit", as in example-robot-data's double pendulum) counts as missing: sampling it would pin
        the joint and make :meth:`base_parameters` see one configuration only.
        """
        lo, hi = self.position_limits
        bounded = np.isfinite(lo) & np.isfinite(hi) & (hi > lo) & (hi - lo < 1e6)
        lo, hi = np.where(bounded, lo, -np.pi), np.where(bounded, hi, np.pi)
        return rng.uniform(lo, hi)

    # ----------------------------------------------------------------- dynamics
    def M(self, q) -> np.ndarray:
        """Joint-space inertia matrix M(q), shape (n, n), symmetric positive definite [kg m²]."""
        return pin.crba(self.model, self.data, self.config(q))

    def C(self, q, v) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q̇) of (2.3.1) (Christoffel form), shape (n, n)."""
        return pin.computeCoriolisMatrix(self.model, self.data, self.config(q), self.check(v, "v"))

    def G(self, q) -> np.ndarray:
        """Generalised gravity G(q), shape (n,) [N m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, self.config(q))

    def gravity_derivative(self, q) -> np.ndarray:
        """∂G/∂q(q), shape (n, n) [N m/rad] (Pinocchio's analytic gravity derivatives; a fresh array).

        After the call ``self.data.g`` holds G(q) as well (one Pinocchio pass gives both), which the
        hot paths of the laws use; :meth:`gravity_and_derivative` returns the pair."""
        return pin.computeGeneralizedGravityDerivatives(self.model, self.data, self.config(q))

    def gravity_and_derivative(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(G(q) (n,) [N m], ∂G/∂q(q) (n, n) [N m/rad]) from one Pinocchio pass."""
        dG = pin.computeGeneralizedGravityDerivatives(self.model, self.data, self.config(q))
        return self.data.g.copy(), dG

    def forward_dynamics_kernel(self) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """The unchecked ABA of this arm for integrators' hot loops: ``f(q, v, tau) -> q̈`` (n,) [rad/s²] with
        q the Pinocchio configuration (= the angles when ``model.nq == n``), v, tau float64 (n,),
        trusted (no checks, no damping: pass tau - D v). Its own Pinocchio data: safe beside the arm's calls."""
        return functools.partial(pin.aba, self.model, self.model.createData())

    def gravity_kernel(self) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The unchecked ``g(q) -> (G(q), ∂G/∂q(q))`` for laws' hot loops, q the Pinocchio configuration
        (the angles when ``model.nq == n``). One Pinocchio pass; G is a view of the kernel's own data,
        overwritten by the next call (copy it to keep it)."""
        model, data = self.model, self.model.createData()
        derivatives = pin.computeGeneralizedGravityDerivatives

        def gravity(q):
            dG = derivatives(model, data, q)
            return data.g, dG

        return gravity

    def rnea_kernel(self) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """The unchecked ``rnea(q, v, a) -> M(q) a + C(q, v) v + G(q)`` [N m] (RNEA, no damping) for laws'
        hot loops, q the Pinocchio configuration (the angles when ``model.nq == n``). The result is a view
        of the kernel's own data, overwritten by the next call (copy it to keep it)."""
        model, data = self.model, self.model.createData()
        rnea = pin.rnea

        def inverse(q, v, a):
            return rnea(model, data, q, v, a)

        return inverse

    def parameterized(self) -> ParameterizedDynamics:
        """Rigid-body queries of this arm's kinematics with inertial parameters set in place
        (:class:`ParameterizedDynamics`: estimated or base-parameter models, updated every sample)."""
        return ParameterizedDynamics(self)

    def nle(self, q, v) -> np.ndarray:
        """C(q, q̇) q̇ + G(q), shape (n,) [N m]."""
        return pin.nonLinearEffects(self.model, self.data, self.config(q), self.check(v, "v"))

    def inverse_dynamics(self, q, v, a, damping=None) -> np.ndarray:
        """τ = M a + C(q, v) v + G + D v, shape (n,) [N m] (RNEA plus link damping; ``damping``
        (n,) overrides D)."""
        v = self.check(v, "v")
        D = self.damping if damping is None else damping
        return pin.rnea(self.model, self.data, self.config(q), v, self.check(a, "a")) + D * v

    def forward_dynamics(self, q, v, tau, damping=None) -> np.ndarray:
        """q̈ from M q̈ + C v + G + D v = τ (ABA, no explicit inverse), shape (n,) [rad/s²]."""
        v = self.check(v, "v")
        D = self.damping if damping is None else damping
        return pin.aba(self.model, self.data, self.config(q), v, self.check(tau, "tau") - D * v)

    def kinetic_energy(self, q, v) -> float:
        """½ q̇ᵀ M(q) q̇ [J]."""
        return float(pin.computeKineticEnergy(self.model, self.data, self.config(q), self.check(v, "v")))

    def potential_energy(self, q) -> float:
        """Gravitational potential energy E_p1(q) [J] (zero reference at the base origin)."""
        return float(pin.computePotentialEnergy(self.model, self.data, self.config(q)))

    # ----------------------------------------------------------------- regressors (P5)
    def regressor(self, q, v, a, v_ref=None) -> np.ndarray:
        """Joint torque regressor, shape (n, p), p = 10 × bodies.

        ``v_ref is None``: ``Y(q, v, a) π = M a + C(q, v) v + G``.
        Otherwise the Slotine-Li regressor ``Y π = M a + C(q, v) v_ref + G`` (``a`` is then q̈_r),
        obtained by polarisation of Pinocchio's regressor (C is the Christoffel form, bilinear and
        symmetric in its velocity arguments):
        ``Y(q, v, v_r, a_r) = Y(q, 0, a_r) + ¼ [Y(q, v + v_r, 0) - Y(q, v - v_r, 0)]``.
        """
        qp, v, a = self.config(q), self.check(v, "v"), self.check(a, "a")
        reg = pin.computeJointTorqueRegressor
        shape = (self.n, self.pi.size)  # eigenpy returns a 1-row matrix as a 1-D array: keep (n, p) for n = 1
        if v_ref is None:
            return reg(self.model, self.data, qp, v, a).reshape(shape)
        v_ref = self.check(v_ref, "v_ref")
        zero = np.zeros(self.n)
        Y = reg(self.model, self.data, qp, zero, a).reshape(shape)
        Yp = reg(self.model, self.data, qp, v + v_ref, zero).reshape(shape)
        Y += 0.25 * (Yp - reg(self.model, self.data, qp, v - v_ref, zero).reshape(shape))
        return Y

    def velocity_regressor(self, q, v) -> np.ndarray:
        """Y0, shape (n, p), with ``Y0 π = C(q, v) v`` (no inertia and no gravity term): Pinocchio's regressor
        at zero acceleration on a copy of the model with gravity off (its own data, made on first use).

        With it the Slotine-Li regressor takes two passes instead of :meth:`regressor`'s three, by
        polarisation of the symmetric bilinear C(q, ·)·: ``Y(q, v, v_r, a_r) = Y(q, w, a_r) - Y0(q, z)`` with
        w = (v + v_r)/2, z = (v - v_r)/2 (equal to :meth:`regressor`'s form to round-off)."""
        qp, v = self.config(q), self.check(v, "v")
        model, data = self._gravity_free()
        return pin.computeJointTorqueRegressor(model, data, qp, v, np.zeros(self.n)).reshape(self.n, self.pi.size)

    def _gravity_free(self) -> tuple:
        """(model with gravity off, its data), one per arm object (module-level weak cache: copies and pickles of
        the arm do not share it)."""
        pair = _GRAVITY_FREE.get(self)
        if pair is None:
            model = self.model.copy()
            model.gravity = pin.Motion.Zero()
            pair = _GRAVITY_FREE[self] = (model, model.createData())
        return pair

    def base_parameters(self, *, drop_zero: bool = False, structural_zeros: Sequence[str] = (),
                        samples: int | None = None, seed: int = 0, tol: float = 1e-8) -> BaseParameters:
        """Identifiable parameter combinations from a QR of stacked regressors at random states.

        Parameters
        ----------
        drop_zero : bool
            Treat parameters that are exactly zero in this arm's URDF (e.g. a point mass's rotational
            inertia, a first moment off the link line) as structurally zero.
        structural_zeros : sequence of str
            Further parameter names (``"MY2"``, ...) to treat as structurally zero.
        samples, seed :
            Number of random states (default enough for 3 rows per parameter) and RNG seed.
        tol : float
            A column is dependent when its component orthogonal to the preceding columns is below
            ``tol`` times its norm.
        """
        return _base_parameters_cached(self, bool(drop_zero), tuple(structural_zeros), samples, seed, tol)

    # ----------------------------------------------------------------- kinematics
    def frame_placement(self, q, frame: str | None = None) -> pin.SE3:
        """World placement of a frame (default: the end-effector frame)."""
        fid = self._ee if frame is None else self._frame_id(frame)
        pin.forwardKinematics(self.model, self.data, self.config(q))
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def frame_position(self, q, frame: str | None = None) -> np.ndarray:
        """World position of a frame (default: the end effector), shape (3,) [m]."""
        return self.frame_placement(q, frame).translation.copy()

    def frame_jacobian(self, q, frame: str | None = None) -> np.ndarray:
        """Frame Jacobian in LOCAL_WORLD_ALIGNED, shape (6, n): rows 0:3 linear, 3:6 angular velocity."""
        fid = self._ee if frame is None else self._frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, self.config(q), fid,
                                        pin.LOCAL_WORLD_ALIGNED).reshape(6, self.n)  # (6,) when n = 1

    # ----------------------------------------------------------------- geometry (lazy)
    @functools.cached_property
    def _geometry(self) -> tuple:
        if self._geometry_factory is None:
            return pin.GeometryModel(), pin.GeometryModel()
        return self._geometry_factory()

    @property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry (built on first access)."""
        return self._geometry[0]

    @property
    def collision_model(self) -> pin.GeometryModel:
        """Collision geometry (built on first access)."""
        return self._geometry[1]

    # ----------------------------------------------------------------- self-collision distance
    @functools.cached_property
    def _self_collision(self) -> tuple:
        """(GeometryModel of convex hulls with the checked pairs, ((link a, link b), ...), notice or None)."""
        import coal

        source = self.collision_model
        if source.ngeoms == 0:
            return None, (), (f"{self.name}: no collision geometry (the URDF has no <collision> elements, or the "
                              "arm was not loaded from a URDF): self-collision distances are not available")
        hulls = pin.GeometryModel()
        for g in source.geometryObjects:
            shape = g.geometry
            if isinstance(shape, coal.BVHModelBase):
                shape.buildConvexRepresentation(False)
                shape = shape.convex
            hulls.addGeometryObject(pin.GeometryObject(g.name, g.parentJoint, g.parentFrame, g.placement, shape))
        bearing = {g.parentJoint for g in hulls.geometryObjects}
        parents = list(self.model.parents)

        def carrier(j):  # the nearest ancestor joint whose body carries collision geometry (0: the base)
            j = parents[j]
            while j != 0 and j not in bearing:
                j = parents[j]
            return j

        names = []
        for a in range(hulls.ngeoms):
            for b in range(a + 1, hulls.ngeoms):
                ja, jb = hulls.geometryObjects[a].parentJoint, hulls.geometryObjects[b].parentJoint
                if ja == jb or carrier(ja) == jb or carrier(jb) == ja:
                    continue
                hulls.addCollisionPair(pin.CollisionPair(a, b))
                names.append(tuple(self.model.frames[hulls.geometryObjects[k].parentFrame].name for k in (a, b)))
        notice = None
        if not names:
            notice = (f"{self.name}: no pair of non-adjacent links carries collision geometry: self-collision "
                      "distances are not available")
        elif self.missing_collision_links:
            notice = (f"{self.name}: the collision meshes of link(s) {list(self.missing_collision_links)} are "
                      "missing (check_meshes=False): those links are left out of the self-collision distances")
        return (hulls if names else None), tuple(names), notice

    @property
    def self_collision_pairs(self) -> tuple[tuple[str, str], ...]:
        """The (link, link) pairs :meth:`self_collision_distance` checks, one per pair of collision bodies
        (empty when there are none; see :attr:`self_collision_notice`). Builds the collision geometry."""
        return self._self_collision[1]

    @property
    def self_collision_notice(self) -> str | None:
        """Why self-collision distances are unavailable or incomplete (no collision geometry, no
        non-adjacent pair, missing collision meshes), or None when every link's collision geometry is checked."""
        return self._self_collision[2]

    def self_collision_distance(self, q) -> SelfDistance | None:
        """Minimum distance between the collision bodies of non-adjacent links at configurations ``q``.

        Each collision body is replaced by its convex hull (a mesh by the hull of its vertices, primitives
        as they are), so the distance is signed: negative is the penetration depth of two overlapping hulls,
        and a hull never lies inside its mesh's surface, so the distance never exceeds the meshes' (it is
        conservative). Pairs of links adjacent in the kinematic tree are excluded, since their meshes touch by
        construction at the joint: bodies on the same moving joint (links rigidly attached through fixed or
        locked joints) and bodies on a joint and on its parent joint, where joints whose links carry no
        collision geometry are skipped when finding the parent (and the base counts as the parent of the
        first joints). Every other pair is checked; an SRDF's disabled pairs are not read.

        Parameters
        ----------
        q : array_like, shape (n,) or (P, n)
            Joint coordinates [rad or m].

        Returns
        -------
        SelfDistance or None
            ``minimum`` (P,) [m] and the ``pair`` of links attaining it at each configuration, ``distances``
            (P, K) [m] for the K :attr:`self_collision_pairs`. None, with a warning giving the reason
            (:attr:`self_collision_notice`), when the arm has no collision geometry or no non-adjacent pair
            carries any; when some collision meshes are missing the distances of the others are returned and
            the warning names the links left out.

        Notes
        -----
        About 1 ms per configuration on panda (75 pairs of hulls): evaluate it on a coarse grid.
        """
        hulls, names, notice = self._self_collision
        if notice is not None:
            warnings.warn(f"flexarm: {notice}", UserWarning, stacklevel=2)
        if hulls is None:
            return None
        Q = np.asarray(q, dtype=float)
        single = Q.ndim == 1
        Q = np.atleast_2d(Q)
        if Q.ndim != 2 or Q.shape[1] != self.n:
            raise ConfigError(f"q has shape {np.shape(q)}, expected ({self.n},) or (P, {self.n})")
        data, gdata = self.model.createData(), pin.GeometryData(hulls)
        D = np.empty((len(Q), len(names)))
        for k, qk in enumerate(Q):
            pin.computeDistances(self.model, data, hulls, gdata, self.config(qk))
            D[k] = [r.min_distance for r in gdata.distanceResults]
        idx = np.argmin(D, axis=1)
        return SelfDistance(D[np.arange(len(Q)), idx], tuple(names[i] for i in idx), D, names, single)

    def joints_between(self, frame_a: str, frame_b: str) -> np.ndarray:
        """Indices into q (ascending) of the joints on the kinematic-tree path between two frames (links):
        exactly the joints whose motion changes their relative placement."""
        def chain(fid):
            j, out = self.model.frames[fid].parentJoint, []
            while j != 0:
                out.append(j)
                j = self.model.parents[j]
            return set(out)

        ca, cb = chain(self._frame_id(frame_a)), chain(self._frame_id(frame_b))
        return np.array(sorted(self.model.idx_vs[j] for j in ca ^ cb), dtype=int)

    # ----------------------------------------------------------------- modified arms
    def with_dynamic_parameters(self, pi, *, name: str | None = None) -> RigidArm:
        """The same kinematics with other inertial parameters π (p,) (e.g. an estimated model).

        Raises ConfigError if a body's parameters are not physically consistent (negative mass or
        non-positive-semidefinite rotational inertia about its centre of mass).
        """
        pi = np.asarray(pi, dtype=float)
        if pi.shape != self.pi.shape or not np.all(np.isfinite(pi)):
            raise ConfigError(f"pi must be a finite vector of shape {self.pi.shape}, got shape {pi.shape}")
        model = self.model.copy()
        for j in range(1, model.njoints):
            block = pi[10 * (j - 1): 10 * j]
            if block[0] < 0:
                raise ConfigError(f"body of joint {self.joint_names[j - 1]!r}: mass {block[0]} kg is negative")
            if block[0] == 0:  # FromDynamicParameters divides by the mass (NaN COM): keep the rotational part
                if np.any(block[1:4] != 0):
                    raise ConfigError(f"body of joint {self.joint_names[j - 1]!r}: mass 0 kg with a non-zero "
                                      f"first moment {block[1:4]}")
                xx, xy, yy, xz, yz, zz = block[4:]
                inertia = pin.Inertia(0.0, np.zeros(3), np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]))
            else:
                inertia = pin.Inertia.FromDynamicParameters(block)
            if np.linalg.eigvalsh(inertia.inertia).min() < -1e-9 * max(abs(block).max(), 1.0):
                raise ConfigError(f"body of joint {self.joint_names[j - 1]!r}: rotational inertia is not PSD")
            model.inertias[j] = inertia
        return self._derived(model, name)

    def with_added_mass(self, frame: str, mass: float, com=(0.0, 0.0, 0.0), *, name: str | None = None) -> RigidArm:
        """This arm with a point mass [kg] rigidly attached at ``com`` [m] expressed in ``frame``."""
        if not np.isfinite(mass) or mass <= 0:
            raise ConfigError(f"mass must be finite and > 0, got {mass}")
        com = np.asarray(com, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ConfigError(f"com must be 3 finite numbers, got {com!r}")
        fid = self._frame_id(frame)
        fr = self.model.frames[fid]
        model = self.model.copy()
        point = pin.Inertia(float(mass), com, np.zeros((3, 3)))
        model.inertias[fr.parentJoint] = model.inertias[fr.parentJoint] + fr.placement.act(point)
        return self._derived(model, name or f"{self.name}+{mass:g}kg@{frame}")

    def _derived(self, model: pin.Model, name: str | None) -> RigidArm:
        arm = RigidArm(model, name=name or self.name, ee_frame=self.ee_frame, damping=self.damping.copy(),
                       geometry=self._geometry_factory, source=self.source)
        arm.missing_collision_links = self.missing_collision_links
        return arm

    def copy(self) -> RigidArm:
        """An independent arm (own ``pin.Data``) sharing the model: safe to use from another thread."""
        other = object.__new__(RigidArm)
        other.__dict__.update({k: v for k, v in self.__dict__.items() if k != "data"})
        other.data = self.model.createData()
        return other

    def __repr__(self) -> str:
        kinds = ", ".join(f"{n}:{k[0]}" for n, k in zip(self.joint_names, self.joint_kinds, strict=True))
        return f"RigidArm({self.name!r}, n={self.n}, joints=[{kinds}], ee={self.ee_frame!r})"


class ParameterizedDynamics:
    """M, C, G, forward and Slotine-Li dynamics of one arm's kinematics for a parameter vector set in place.

    A private copy of the arm's Pinocchio model whose inertias :meth:`set_inertial` overwrites (an estimate
    or a base-parameter realisation need not be physically consistent body by body: no check, unlike
    :meth:`RigidArm.with_dynamic_parameters`; ABA is the exact block factorisation of M⁻¹ whenever M is
    positive definite). Inputs are trusted (float64, shape (n,)); ``q`` is the joint angles, converted
    to the Pinocchio configuration only for continuous joints. No damping: the caller adds its own.
    """

    def __init__(self, arm: RigidArm):
        self.arm, self.n = arm, arm.n
        self.model = arm.model.copy()
        self.data = self.model.createData()
        self._plain = self.model.nq == arm.n

    def set_inertial(self, pi) -> None:
        """Write the inertial parameters π (10 per body, Pinocchio's order, shape (10 n,)) into the model."""
        pi = np.asarray(pi, dtype=float)
        for j in range(1, self.model.njoints):
            self.model.inertias[j] = pin.Inertia.FromDynamicParameters(pi[10 * (j - 1):10 * j])

    def config(self, q) -> np.ndarray:
        """The Pinocchio configuration of the angles q (q itself without continuous joints)."""
        return q if self._plain else self.arm.config(q)

    def forward(self, q, v, tau) -> np.ndarray:
        """q̈ = M⁻¹(τ - C(q, v) v - G) (ABA) [rad/s²]."""
        return pin.aba(self.model, self.data, self.config(q), v, tau)

    def inverse(self, q, v, a) -> np.ndarray:
        """M a + C(q, v) v + G (RNEA) [N m]."""
        return pin.rnea(self.model, self.data, self.config(q), v, a)

    def slotine_li(self, q, v, a, v_ref) -> np.ndarray:
        """M a + C(q, v) v_ref + G [N m] (the Slotine-Li form Y(q, v, v_ref, a) π): RNEA(q, v, a) + C(q, v)(v_ref - v)
        (Pinocchio's C is the Christoffel form, so C(q, v) w is the bilinear term)."""
        qp = self.config(q)
        rnea = pin.rnea(self.model, self.data, qp, v, a)
        return rnea + pin.computeCoriolisMatrix(self.model, self.data, qp, v).dot(v_ref - v)

    def coriolis(self, q, v) -> np.ndarray:
        """C(q, v) (n, n), Christoffel form."""
        return pin.computeCoriolisMatrix(self.model, self.data, self.config(q), v)

    def mass(self, q) -> np.ndarray:
        """M(q) (n, n) [kg m²] (symmetric, both triangles filled)."""
        return pin.crba(self.model, self.data, self.config(q))

    def gravity(self, q) -> np.ndarray:
        """G(q) (n,) [N m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, self.config(q))


@functools.lru_cache(maxsize=32)
def _base_parameters_cached(arm: RigidArm, drop_zero: bool, structural_zeros: tuple[str, ...],
                            samples: int | None, seed: int, tol: float) -> BaseParameters:
    p = arm.pi.size
    unknown = [s for s in structural_zeros if s not in arm.parameter_names]
    if unknown:
        raise ConfigError(f"structural_zeros names unknown parameters {unknown}; names are like 'MY2', 'ZZ1'")
    zero = np.zeros(p, dtype=bool)
    if drop_zero:
        zero |= np.abs(arm.pi) <= 1e-12 * max(np.abs(arm.pi).max(), 1e-300)
    for s in structural_zeros:
        zero[arm.parameter_names.index(s)] = True
    rng = np.random.default_rng(seed)
    count = samples or int(np.ceil(3 * p / arm.n)) + 10
    W = np.vstack([arm.regressor(arm.random_configuration(rng), rng.standard_normal(arm.n),
                                 rng.standard_normal(arm.n)) for _ in range(count)])
    kinds = [name.rstrip("0123456789") for name in arm.parameter_names]
    order = sorted((k for k in range(p) if not zero[k]),
                   key=lambda k: (_LEAD_PREFERENCE.index(kinds[k]), k))
    norms = np.linalg.norm(W, axis=0)
    scale = norms.max()
    R = np.linalg.qr(W[:, order], mode="r")
    independent = [order[i] for i in range(len(order))
                   if norms[order[i]] > 1e-12 * scale and abs(R[i, i]) > tol * norms[order[i]]]
    dependent = [k for k in order if k not in independent]
    cols = np.array(sorted(independent, key=lambda k: k), dtype=int)
    beta, *_ = np.linalg.lstsq(W[:, cols], W[:, dependent], rcond=None) if dependent else (None,)
    K = np.zeros((cols.size, p))
    K[np.arange(cols.size), cols] = 1.0
    if dependent:
        beta[np.abs(beta) < 1e-9] = 0.0
        K[:, dependent] = beta
    names, combos = [], []
    for i, c in enumerate(cols):
        terms = [(K[i, k], arm.parameter_names[k]) for k in range(p) if k != c and K[i, k] != 0.0]
        names.append(arm.parameter_names[c] + ("R" if terms else ""))
        combos.append(" ".join([arm.parameter_names[c]] + [f"{'+' if w > 0 else '-'} {abs(w):.6g}*{nm}"
                                                           for w, nm in terms]))
    return BaseParameters(tuple(names), cols, K, np.flatnonzero(zero), tuple(combos))
