"""Estimators of the flexible-joint model (2.2.5)-(2.2.6) from an :class:`~flexarm.identify.data.IdentificationData`.

Parameter vector (the order of :mod:`flexarm.flexjoint.parameterization`, friction appended when asked):

    P = [ Ks (n) | π_b (r) | D (n) | Jm (n) | Dm (n) | Fc1 (n) | Fc2 (n) ]

with π_b the base parameters of the rigid arm (:meth:`flexarm.RigidArm.base_parameters`), Fc1 / Fc2 Coulomb
friction on the link / motor side (torque -Fc sgn(q̇)). Equations per sample (inverse dynamic model, IDIM):

* link side (2.2.5):  Y_b(q1, q̇1, q̈1) π_b + D q̇1 + Fc1 sgn(q̇1) + Ks (q1 - q2) = 0, or, with joint-torque
  sensors, Y_b π_b + D q̇1 + Fc1 sgn(q̇1) = τ_J together with Ks (q2 - q1) = τ_J;
* motor side (2.2.6): Jm q̈2 + Dm q̇2 + Fc2 sgn(q̇2) + Ks (q2 - q1) = u.

Stacked over the samples this is A P = b, linear in P (the homogeneous link rows fix the link parameters
relative to Ks, the motor rows fix the scale through the measured u). Estimators:

* :func:`flexible_ls` — IDIM-LS, P̂ = argmin ||A P - b||², or IDIM-WLS (Gautier and Khalil): each of the 2n
  (3n) equation types k is weighted by 1/σ̂_k, σ̂_k² = ||r_k||² / (N_k - p/(2n)) from the LS residuals r_k.
  Standard deviations from the residual covariance: cov(P̂) = σ̂² (AᵀA)⁻¹, σ̂² = ||A P̂ - b||² / (m - p)
  (after weighting for WLS).
* :func:`link_ls` — the rigid link side alone, Y_b π_b + D q̇1 (+ Fc1 sgn q̇1) = τ_J, with τ_J from joint-torque
  sensors or Ks (q2 - q1) with known stiffnesses (e.g. from :func:`drive_ls`).
* :func:`drive_ls` — per joint, the motor side alone: Jm q̈2 + Dm q̇2 + Ks (q2 - q1) (+ Fc2 sgn q̇2) = u, three
  (four) unknowns per joint.
* :func:`physical_ls` — the same weighted least squares over the *full* inertial vector π (π_b = K π) with every
  body's 4×4 pseudo-inertia J = [[½ tr(I) 1 - I, h], [hᵀ, m]] ⪰ 0 (Wensing, Kim and Slotine 2017), Ks, Jm > 0
  and D, Dm, Fc >= 0: a semidefinite program solved by cvxpy (Clarabel, else SCS) on the triangular factor of the
  QR of A (the same objective, p rows). A tiny ridge 10⁻¹² ||A||² ||π - π_prior||² to the URDF's π picks the
  non-identifiable part; the result always passes :meth:`flexarm.RigidArm.with_dynamic_parameters`.

Signals (:func:`prepare`): ``derivatives="exact"`` uses the logged velocities and accelerations as they are
(the simulated noiseless experiment logs the plant's own accelerations: the estimators are then exact);
``"filtered"`` (default otherwise) low-passes positions and torques with a zero-phase Butterworth filter
(``scipy.signal.filtfilt``, order 4, cut-off f_c), differentiates the filtered positions by central
differences (O(T²)), trims 5/f_c at each end and decimates by ⌊f_s / (5 f_c)⌋ (parallel decimation: regressor
and torques are filtered alike, so the filter's gain is the same on both sides of A P = b).
Default f_c: 10 × the excitation bandwidth when the data say it (``meta["bandwidth"]``), else 2 % of the sample
rate, capped at 10 % of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.signal

from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError
from flexarm.identify.data import IdentificationData

#: Groups of P, in order.
GROUPS = ("stiffness", "base_parameters", "link_damping", "rotor_inertia", "motor_damping", "coulomb_link",
          "coulomb_motor")
_PREFIX = {"stiffness": "Ks", "link_damping": "D", "rotor_inertia": "Jm", "motor_damping": "Dm",
           "coulomb_link": "Fc1_", "coulomb_motor": "Fc2_"}


@dataclass(frozen=True)
class Preprocessing:
    """Filtering and decimation settings (see the module docstring); None: derived from the data.

    ``zero_order_hold``: the logged u[k] is the torque *held* on [t_k, t_k+1) (a commanded torque, as in the
    simulator: ``meta["zero_order_hold"]``), so the filtered path uses (u[k-1] + u[k]) / 2 at t_k; default: the
    data's ``meta`` (False for a file: a torque measured from the currents at t_k).
    """

    derivatives: str | None = None
    cutoff: float | None = None
    order: int = 4
    decimate: int | None = None
    trim: float | None = None
    zero_order_hold: bool | None = None

    def __post_init__(self):
        if self.derivatives not in (None, "exact", "filtered"):
            raise ConfigError(f"derivatives must be 'exact' or 'filtered', got {self.derivatives!r}")
        if self.cutoff is not None and not (np.isfinite(self.cutoff) and self.cutoff > 0):
            raise ConfigError(f"cutoff must be a finite frequency > 0 [Hz], got {self.cutoff!r}")
        if int(self.order) != self.order or self.order < 1:
            raise ConfigError(f"order must be an integer >= 1, got {self.order!r}")
        if self.decimate is not None and (int(self.decimate) != self.decimate or self.decimate < 1):
            raise ConfigError(f"decimate must be an integer >= 1, got {self.decimate!r}")
        if self.trim is not None and not (np.isfinite(self.trim) and self.trim >= 0):
            raise ConfigError(f"trim must be a finite time >= 0 [s], got {self.trim!r}")


@dataclass(frozen=True)
class Signals:
    """Prepared signals, each (N', n) (None when absent), and how they were made."""

    q1: np.ndarray | None
    v1: np.ndarray | None
    a1: np.ndarray | None
    q2: np.ndarray
    v2: np.ndarray
    a2: np.ndarray
    u: np.ndarray
    tau: np.ndarray | None
    settings: dict


def prepare(data: IdentificationData, pre: Preprocessing | None = None) -> Signals:
    """Velocities and accelerations of the data set, exact or by zero-phase filtering (module docstring)."""
    pre = pre or Preprocessing()
    mode = pre.derivatives or ("exact" if data.has("a2") else "filtered")
    if mode == "exact":
        data.require("v2", "a2", who="derivatives='exact'")
        if data.has("q1"):
            data.require("v1", "a1", who="derivatives='exact' with link positions")
        return Signals(data.q1, data.v1, data.a1, data.q2, data.v2, data.a2, data.u, data.tau,
                       {"derivatives": "exact", "samples": data.N})
    fs = 1.0 / data.sample_time
    if pre.cutoff is None:
        bw = data.meta.get("bandwidth")
        fc = 10.0 * float(bw) if bw else 0.02 * fs
        fc = min(fc, 0.1 * fs)
    else:
        fc = float(pre.cutoff)
        if fc >= 0.5 * fs:
            raise ConfigError(f"cutoff {fc} Hz must be below the Nyquist frequency {0.5 * fs} Hz")
    k = pre.decimate or max(1, int(fs / (5.0 * fc)))
    trim = 5.0 / fc if pre.trim is None else pre.trim
    b, a = scipy.signal.butter(pre.order, fc / (0.5 * fs))
    padlen = min(3 * max(len(a), len(b)) * 10, data.N - 1)

    def low(x):
        return scipy.signal.filtfilt(b, a, x, axis=0, padlen=padlen)

    T = data.sample_time

    def derive(q):
        qf = low(q)
        v = np.gradient(qf, T, axis=0)
        return qf, v, np.gradient(v, T, axis=0)

    keep = np.flatnonzero((data.t >= data.t[0] + trim - 1e-12) & (data.t <= data.t[-1] - trim + 1e-12))[::k]
    if keep.size < 3:
        raise ConfigError(f"the data set ({data.duration:g} s) is too short for trimming {trim:g} s at each end")
    q2, v2, a2 = (z[keep] for z in derive(data.q2))
    q1 = v1 = a1 = None
    if data.has("q1"):
        q1, v1, a1 = (z[keep] for z in derive(data.q1))
    tau = low(data.tau)[keep] if data.has("tau") else None
    u = data.u
    hold = data.meta.get("zero_order_hold", False) if pre.zero_order_hold is None else pre.zero_order_hold
    if hold:
        # u[k] was held on [t_k, t_k+1): it acts like the smooth torque at t_k + T/2, so the torque at t_k is the
        # mean of the two held values around it (a half-sample delay otherwise looks like extra motor damping)
        u = np.vstack([u[:1], 0.5 * (u[1:] + u[:-1])])
    return Signals(q1, v1, a1, q2, v2, a2, low(u)[keep], tau,
                   {"derivatives": "filtered", "cutoff": fc, "order": pre.order, "decimate": k, "trim": trim,
                    "samples": int(keep.size)})


@dataclass(frozen=True, eq=False)
class Estimate:
    """Estimated parameters with their standard deviations.

    Attributes
    ----------
    names, groups : tuple of str
        One per estimated parameter (``"Ks1"``, ``"ZZ1R"``, ``"Jm2"``, ...) and its group (:data:`GROUPS`).
    values, std : (p,)
        Estimates and standard deviations (NaN where not defined, e.g. the physically consistent solve).
    method : str
        ``"ls"``, ``"wls"``, ``"physical"``, ``"link_ls"``, ``"drive_ls"``, ...
    residual_rms : dict
        RMS residual [N m] per equation type (``"link"``, ``"motor"``, ``"spring"``), each (n,).
    condition : float
        κ of the (column-scaled) regressor A.
    samples : int
        Samples used.
    base : BaseParameters or None
        The base parameter structure (link-side estimates).
    pi : (10 b,) or None
        A full inertial vector with K π = π̂_b (physically consistent for ``"physical"``).
    settings : dict
        Preprocessing and solver details.
    """

    names: tuple[str, ...]
    groups: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    method: str
    residual_rms: dict
    condition: float
    samples: int
    base: object = None
    pi: np.ndarray | None = None
    settings: dict = field(default_factory=dict)

    def group(self, name: str) -> np.ndarray:
        """The values of one group (:data:`GROUPS`); ConfigError when it was not estimated."""
        idx = [i for i, g in enumerate(self.groups) if g == name]
        if not idx:
            raise ConfigError(f"{self.method} estimate has no {name} (groups: {sorted(set(self.groups))})")
        return self.values[idx]

    def group_std(self, name: str) -> np.ndarray:
        """Standard deviations of one group."""
        self.group(name)
        return self.std[[i for i, g in enumerate(self.groups) if g == name]]

    def has(self, name: str) -> bool:
        """True when the group ``name`` (one of :data:`GROUPS`) was estimated (:meth:`group` would not raise)."""
        return name in self.groups

    @property
    def stiffness(self) -> np.ndarray:
        """Joint stiffnesses Ks (n,) [N m/rad], the ``"stiffness"`` group (ConfigError if not estimated)."""
        return self.group("stiffness")

    @property
    def rotor_inertia(self) -> np.ndarray:
        """Rotor inertias reflected to the link side Jm (n,) [kg m²], the ``"rotor_inertia"`` group
        (ConfigError if not estimated)."""
        return self.group("rotor_inertia")

    @property
    def motor_damping(self) -> np.ndarray:
        """Motor viscous dampings at link level Dm (n,) [N m s/rad], the ``"motor_damping"`` group
        (ConfigError if not estimated)."""
        return self.group("motor_damping")

    @property
    def link_damping(self) -> np.ndarray:
        """Link viscous dampings D (n,) [N m s/rad], the ``"link_damping"`` group (ConfigError if not
        estimated)."""
        return self.group("link_damping")

    @property
    def base_parameters(self) -> np.ndarray:
        """Base parameters π_b (r,) of the rigid arm (named in ``names``; kg, kg m or kg m² by parameter), the
        ``"base_parameters"`` group (ConfigError if not estimated)."""
        return self.group("base_parameters")

    def as_dict(self) -> dict:
        """{group: {"names", "values", "std"}} (lists, for JSON)."""
        out = {}
        for g in GROUPS:
            if self.has(g):
                idx = [i for i, gg in enumerate(self.groups) if gg == g]
                out[g] = {"names": [self.names[i] for i in idx], "values": self.values[idx].tolist(),
                          "std": self.std[idx].tolist()}
        return out


# ---------------------------------------------------------------------------- the stacked system
@dataclass(frozen=True)
class _System:
    A: np.ndarray          # (m, p)
    b: np.ndarray          # (m,)
    kinds: np.ndarray      # (m,) equation type index: 0..n-1 link j, n..2n-1 motor j, 2n..3n-1 spring j
    names: tuple
    groups: tuple
    base: object
    link_cols: slice       # the π_b columns


def _names(arm: RigidArm, base, groups_present) -> tuple[tuple, tuple]:
    names, groups = [], []
    for g in groups_present:
        if g == "base_parameters":
            names += list(base.names)
            groups += [g] * base.size
        else:
            names += [f"{_PREFIX[g]}{j + 1}" for j in range(arm.n)]
            groups += [g] * arm.n
    return tuple(names), tuple(groups)


def _base_rows(arm: RigidArm, base, q, v, a) -> np.ndarray:
    """(N, n, r): Y_b at every sample."""
    return np.stack([base.reduce(arm.regressor(q[k], v[k], a[k])) for k in range(len(q))])


def _diag_block(x: np.ndarray) -> np.ndarray:
    """(N, n) -> (N, n, n) with diag(x_k) per sample."""
    N, n = x.shape
    out = np.zeros((N, n, n))
    out[:, np.arange(n), np.arange(n)] = x
    return out


def _flexible_system(arm: RigidArm, s: Signals, friction: tuple[str, ...]) -> _System:
    if s.q1 is None:
        raise ConfigError("flexible_ls needs link positions q1 (link encoders); with motor-side data only use the "
                          "frequency-response route (flexarm.identify.frequency)")
    base = arm.base_parameters()
    N, n = s.q2.shape
    r = base.size
    groups = ["stiffness", "base_parameters", "link_damping", "rotor_inertia", "motor_damping"]
    groups += [f"coulomb_{side}" for side in ("link", "motor") if side in friction]
    names, glist = _names(arm, base, groups)
    p = len(names)
    sensor = s.tau is not None
    rows = 3 if sensor else 2
    A = np.zeros((N, rows, n, p))
    b = np.zeros((N, rows, n))
    dq = s.q2 - s.q1
    c = 0
    # Ks columns
    if sensor:
        A[:, 2, :, c:c + n] = _diag_block(dq)
        b[:, 2] = s.tau
        b[:, 0] = s.tau
    else:
        A[:, 0, :, c:c + n] = _diag_block(-dq)
    A[:, 1, :, c:c + n] = _diag_block(dq)
    c += n
    A[:, 0, :, c:c + r] = _base_rows(arm, base, s.q1, s.v1, s.a1)
    link = slice(c, c + r)
    c += r
    A[:, 0, :, c:c + n] = _diag_block(s.v1)
    c += n
    A[:, 1, :, c:c + n] = _diag_block(s.a2)
    c += n
    A[:, 1, :, c:c + n] = _diag_block(s.v2)
    c += n
    if "link" in friction:
        A[:, 0, :, c:c + n] = _diag_block(np.sign(s.v1))
        c += n
    if "motor" in friction:
        A[:, 1, :, c:c + n] = _diag_block(np.sign(s.v2))
        c += n
    b[:, 1] = s.u
    kinds = np.broadcast_to((np.arange(rows)[:, None] * n + np.arange(n)[None, :]), (N, rows, n))
    return _System(A.reshape(-1, p), b.reshape(-1), kinds.reshape(-1), names, tuple(glist), base, link)


def _solve(system: _System, method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(P̂, std, row weights, κ) of LS or WLS on the column-scaled system."""
    A, b = system.A, system.b
    w = np.ones(len(b))
    P, cov, cond = _weighted_ls(A, b, w)
    if method == "wls":
        r = A @ P - b
        types = np.unique(system.kinds)
        dof_per = max(1.0, A.shape[1] / len(types))
        sig = np.ones(len(types))
        for i, k in enumerate(types):
            m = system.kinds == k
            sig[i] = np.sqrt(np.sum(r[m] ** 2) / max(m.sum() - dof_per, 1.0))
        floor = 1e-12 * max(sig.max(), 1e-300)
        inv = 1.0 / np.maximum(sig, floor)
        lookup = dict(zip(types, inv / np.median(inv), strict=True))  # relative weights (scale-free)
        w = np.array([lookup[k] for k in system.kinds])
        P, cov, cond = _weighted_ls(A, b, w)
    elif method != "ls":
        raise ConfigError(f"method must be 'ls' or 'wls', got {method!r}")
    return P, np.sqrt(np.maximum(np.diag(cov), 0.0)), w, cond


def _weighted_ls(A, b, w):
    Aw, bw = A * w[:, None], b * w
    scale = np.linalg.norm(Aw, axis=0)
    zero = scale == 0
    if zero.any():
        raise ConfigError(f"the data do not excite parameter column(s) {np.flatnonzero(zero).tolist()}: all-zero "
                          "regressor columns")
    As = Aw / scale
    m, p = A.shape
    # one triangular factor of [A S⁻¹ | b]: R, Qᵀb and the residual norm without forming Q
    Raug = np.linalg.qr(np.column_stack([As, bw]), mode="r")
    R, qb = Raug[:p, :p], Raug[:p, p]
    cond = float(np.linalg.cond(R))
    if not np.isfinite(cond) or cond > 1e12:
        raise ConfigError(f"the identification regressor is singular (condition number {cond:.3g}): the data do not "
                          "excite every parameter (use a designed excitation)")
    z = scipy.linalg.solve_triangular(R, qb)
    P = z / scale
    res = As @ z - bw
    sigma2 = float(res @ res) / max(m - p, 1)
    Rinv = scipy.linalg.solve_triangular(R, np.eye(p))
    cov = sigma2 * (Rinv @ Rinv.T) / np.outer(scale, scale)
    return P, cov, cond


def _residual_rms(system: _System, P: np.ndarray, n: int) -> dict:
    r = system.A @ P - system.b
    out = {}
    for label, off in (("link", 0), ("motor", n), ("spring", 2 * n)):
        vals = []
        for j in range(n):
            m = system.kinds == off + j
            if m.any():
                vals.append(float(np.sqrt(np.mean(r[m] ** 2))))
        if vals:
            out[label] = vals
    return out


def _friction(friction) -> tuple[str, ...]:
    friction = (friction,) if isinstance(friction, str) else tuple(friction or ())
    for side in friction:
        if side not in ("link", "motor"):
            raise ConfigError(f"friction sides are 'link' and 'motor', got {side!r}")
    return friction


def _check(data: IdentificationData, arm: RigidArm) -> None:
    if not isinstance(data, IdentificationData):
        raise ConfigError(f"data must be an IdentificationData, got {type(data).__name__}")
    if not isinstance(arm, RigidArm):
        raise ConfigError(f"arm must be a RigidArm (flexarm.load(...)), got {type(arm).__name__}")
    data.check_joints(arm.joint_names)


def _pi_from_base(arm: RigidArm, base, pib: np.ndarray) -> np.ndarray:
    """The full π closest to the URDF's with K π = π̂_b (minimum-norm correction)."""
    K = base.K
    return arm.pi + np.linalg.pinv(K) @ (pib - K @ arm.pi)


def flexible_ls(data: IdentificationData, arm: RigidArm, *, method: str = "ls", friction=(),
                preprocessing: Preprocessing | None = None) -> Estimate:
    """Ks, π_b, D, Jm, Dm (and Coulomb friction) of every joint by IDIM-LS or -WLS (module docstring).

    Parameters
    ----------
    data : IdentificationData
        Needs ``q1`` (link encoders) besides ``q2`` and ``u``; ``tau`` (joint-torque sensors) is used when present.
    arm : RigidArm
        The kinematics (its inertial parameters only give the base-parameter structure and the prior π).
    method : "ls" or "wls"
    friction : sequence of "link", "motor"
        Coulomb friction columns to add.
    preprocessing : Preprocessing, optional

    Returns
    -------
    Estimate
    """
    _check(data, arm)
    s = prepare(data, preprocessing)
    system = _flexible_system(arm, s, _friction(friction))
    P, std, _, cond = _solve(system, method)
    pib = P[system.link_cols]
    return Estimate(system.names, system.groups, P, std, method, _residual_rms(system, P, arm.n), cond,
                    len(s.q2), system.base, _pi_from_base(arm, system.base, pib), dict(s.settings))


def link_ls(data: IdentificationData, arm: RigidArm, *, stiffness=None, method: str = "ls", friction=(),
            preprocessing: Preprocessing | None = None) -> Estimate:
    """The rigid link side: π_b, D (and Fc1) from Y_b(q1, q̇1, q̈1) π_b + D q̇1 (+ Fc1 sgn q̇1) = τ_J.

    τ_J: the data's joint torques ``tau`` (joint-torque sensors) or, given ``stiffness`` Ks (n,) [N m/rad],
    the spring torque Ks (q2 - q1). LS or WLS as :func:`flexible_ls`.
    """
    _check(data, arm)
    data.require("q1", who="link_ls")
    s = prepare(data, preprocessing)
    if stiffness is not None:
        Ks = np.broadcast_to(np.asarray(stiffness, dtype=float), (arm.n,))
        if not np.all(np.isfinite(Ks) & (Ks > 0)):
            raise ConfigError(f"stiffness must be finite and > 0 per joint, got {stiffness!r}")
        tau = Ks * (s.q2 - s.q1)
    elif s.tau is not None:
        tau = s.tau
    else:
        raise ConfigError("link_ls needs joint torques: the data's tau (joint-torque sensors) or stiffness=Ks")
    fr = _friction(friction)
    base = arm.base_parameters()
    groups = ["base_parameters", "link_damping"] + (["coulomb_link"] if "link" in fr else [])
    if "motor" in fr:
        raise ConfigError("link_ls estimates link-side friction only: friction=('link',)")
    names, glist = _names(arm, base, groups)
    N, n = s.q1.shape
    blocks = [_base_rows(arm, base, s.q1, s.v1, s.a1), _diag_block(s.v1)]
    if "link" in fr:
        blocks.append(_diag_block(np.sign(s.v1)))
    A = np.concatenate(blocks, axis=2).reshape(N * n, -1)
    kinds = np.tile(np.arange(n), N)
    system = _System(A, tau.reshape(-1), kinds, names, tuple(glist), base, slice(0, base.size))
    P, std, _, cond = _solve(system, method)
    return Estimate(names, tuple(glist), P, std, f"link_{method}", _residual_rms(system, P, n), cond, N, base,
                    _pi_from_base(arm, base, P[: base.size]), dict(s.settings))


def drive_ls(data: IdentificationData, *, friction: bool = False,
             preprocessing: Preprocessing | None = None) -> Estimate:
    """Per joint, the motor side (2.2.6): Jm q̈2 + Dm q̇2 + Ks (q2 - q1) (+ Fc2 sgn q̇2) = u by least squares
    (three or four unknowns per joint, independent of the link model). Needs ``q1``."""
    if not isinstance(data, IdentificationData):
        raise ConfigError(f"data must be an IdentificationData, got {type(data).__name__}")
    data.require("q1", who="drive_ls")
    s = prepare(data, preprocessing)
    n = data.n
    per = 4 if friction else 3
    vals, stds, conds, rms = np.zeros((per, n)), np.zeros((per, n)), [], []
    for j in range(n):
        cols = [s.q2[:, j] - s.q1[:, j], s.a2[:, j], s.v2[:, j]] + ([np.sign(s.v2[:, j])] if friction else [])
        A = np.column_stack(cols)
        P, cov, cond = _weighted_ls(A, s.u[:, j], np.ones(len(A)))
        vals[:, j], stds[:, j] = P, np.sqrt(np.maximum(np.diag(cov), 0))
        conds.append(cond)
        rms.append(float(np.sqrt(np.mean((A @ P - s.u[:, j]) ** 2))))
    groups = ["stiffness", "rotor_inertia", "motor_damping"] + (["coulomb_motor"] if friction else [])
    names = tuple(f"{_PREFIX[g]}{j + 1}" for g in groups for j in range(n))
    glist = tuple(g for g in groups for _ in range(n))
    return Estimate(names, glist, vals.reshape(-1), stds.reshape(-1), "drive_ls", {"motor": rms}, float(max(conds)),
                    len(s.q2), settings=dict(s.settings))


# ---------------------------------------------------------------------------- physically consistent
def _pseudo_to_pi(J):
    """cvxpy 4x4 pseudo-inertia -> the 10 dynamic parameters [m, h, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]:
    m = J33, h = J[0:3, 3], I = tr(Σ) 1 - Σ with Σ = J[0:3, 0:3]."""
    import cvxpy as cp

    tr = J[0, 0] + J[1, 1] + J[2, 2]
    return cp.hstack([J[3, 3], J[0, 3], J[1, 3], J[2, 3], tr - J[0, 0], -J[0, 1], tr - J[1, 1], -J[0, 2], -J[1, 2],
                      tr - J[2, 2]])


def pseudo_inertia(block) -> np.ndarray:
    """The 4×4 pseudo-inertia [[½ tr(I) 1 - I, h], [hᵀ, m]] of one body's 10 parameters (I about the joint frame)."""
    m, hx, hy, hz, xx, xy, yy, xz, yz, zz = np.asarray(block, dtype=float)
    Inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(Inertia) * np.eye(3) - Inertia
    J[:3, 3] = J[3, :3] = (hx, hy, hz)
    J[3, 3] = m
    return J


def physical_ls(data: IdentificationData, arm: RigidArm, *, method: str = "wls", friction=(),
                preprocessing: Preprocessing | None = None, solver: str | None = None, ridge: float = 1e-6) -> Estimate:
    """The physically consistent solve of the :func:`flexible_ls` problem (module docstring).

    Parameters
    ----------
    data : IdentificationData
        As for :func:`flexible_ls`: needs ``q1`` (link encoders) besides ``q2`` and ``u``; ``tau`` (joint-torque
        sensors) is used when present.
    arm : RigidArm
        The kinematics and the prior: its inertial vector π (the URDF's) gives the base-parameter structure,
        the bodies whose pseudo-inertias are constrained, and the point that ``ridge`` pulls towards.
    method : "ls" or "wls"
        Row weights of the objective (WLS: the weights of :func:`flexible_ls`'s WLS).
    friction : str or sequence of "link", "motor"
        Coulomb friction columns to add (Fc1 on the link side, Fc2 on the motor side, [N m], constrained
        >= 0); empty (default): none.
    preprocessing : Preprocessing, optional
        Filtering and decimation settings of :func:`prepare`; None: derived from the data (the logged
        derivatives when it has accelerations ``a2``, else zero-phase filtered ones).
    solver : str, optional
        cvxpy solver name; default Clarabel when installed, else SCS.
    ridge : float
        Weight (relative to ||A||) of the pull ||π - π_URDF||² that picks the non-identifiable part of π.

    Returns
    -------
    Estimate
        ``pi`` is the full, physically consistent inertial vector; ``std`` is NaN (the constrained estimate
        has no residual covariance of its own: see the LS/WLS estimate).
    """
    try:
        import cvxpy as cp
    except ImportError as exc:  # pragma: no cover - cvxpy is a dependency
        raise ConfigError(f"physical_ls needs cvxpy ({exc})") from None
    _check(data, arm)
    s = prepare(data, preprocessing)
    fr = _friction(friction)
    system = _flexible_system(arm, s, fr)
    P_ls, _, w, cond = _solve(system, method)
    n, base = arm.n, system.base
    A = system.A * w[:, None]
    lc = system.link_cols
    other = np.r_[0:lc.start, lc.stop:A.shape[1]]
    # ||A P - b||² = ||A P_ls - b||² + ||R S (P - P_ls)||² (A S⁻¹ = Q R, S the column norms): the objective
    # is the excess over the LS optimum, zero when P_ls is physical, in units of ||R S P_ls||²
    scale = np.linalg.norm(A, axis=0)
    R = np.linalg.qr(A / scale, mode="r")
    target = R @ (scale * P_ls)
    unit = max(float(np.linalg.norm(target)), 1e-300)
    G_o = R[:, other] / unit  # acting on the scaled non-inertial parameters scale * P
    G_l = (R[:, lc] * scale[lc]) @ base.K / unit  # acting on π [kg, kg m, kg m²]
    bodies = arm.pi.size // 10
    Js = [cp.Variable((4, 4), symmetric=True) for _ in range(bodies)]
    pi = cp.hstack([_pseudo_to_pi(J) for J in Js])
    zs = cp.Variable(len(other))
    ridge = float(ridge) * np.linalg.norm(G_l, 2)
    objective = cp.sum_squares(G_o @ zs + G_l @ pi - target / unit) + cp.sum_squares(ridge * (pi - arm.pi))
    cons = [J >> 0 for J in Js] + [zs >= 0]  # pseudo-inertias PSD; Ks, D, Jm, Dm, Fc >= 0
    prob = cp.Problem(cp.Minimize(objective), cons)
    if solver is None:
        solver = "CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS"
    options = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 500} \
        if solver == "CLARABEL" else {}
    try:
        prob.solve(solver=solver, **options)
    except cp.error.SolverError as exc:
        raise ConfigError(f"physical_ls: solver {solver} failed: {exc}") from None
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise ConfigError(f"physical_ls: solver {solver} ended with status {prob.status}")
    pi_hat = _project_physical(np.asarray(pi.value, dtype=float))
    P = np.empty(A.shape[1])
    P[other] = np.maximum(zs.value / scale[other], 0.0)
    P[lc] = base.K @ pi_hat
    # when the LS optimum itself is physical (a π with K π = π̂_b,LS in the cone, the other parameters >= 0),
    # it is the constrained optimum: return it exactly rather than to the solver's tolerance
    status = prob.status
    # a zero parameter (D = 0, say) comes out of LS as ±1e-16: rounding, not a violation
    rounding = 1e-9 * np.abs(P_ls[other]).max()
    if np.all(P_ls[other] >= -rounding):
        candidate = _physical_with_base(arm, base, P_ls[lc], pi_hat, solver)
        if candidate is not None:
            P, pi_hat, status = P_ls.copy(), candidate, "ls_physical"
            P[other] = np.maximum(P[other], 0.0)
    return Estimate(system.names, system.groups, P, np.full(P.size, np.nan), f"physical_{method}",
                    _residual_rms(system, P, n), cond, len(s.q2), base, pi_hat,
                    {**s.settings, "solver": solver, "status": status})


def _physical_with_base(arm: RigidArm, base, pib: np.ndarray, start: np.ndarray, solver: str):
    """A physically consistent π with K π = π_b (to rounding) nearest ``start``, or None when there is none."""
    import cvxpy as cp

    candidate = start + np.linalg.pinv(base.K) @ (pib - base.K @ start)
    if is_physical(candidate, tol=1e-12):
        return candidate
    Js = [cp.Variable((4, 4), symmetric=True) for _ in range(arm.pi.size // 10)]
    pi = cp.hstack([_pseudo_to_pi(J) for J in Js])
    unit = max(float(np.abs(pib).max()), 1e-300)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(pi - start) / unit**2),
                      [J >> 0 for J in Js] + [base.K @ pi / unit == pib / unit])
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError:
        return None
    if prob.status not in ("optimal", "optimal_inaccurate"):
        return None
    found = _project_physical(np.asarray(pi.value, dtype=float))
    if np.max(np.abs(base.K @ found - pib)) > 1e-9 * unit:
        return None
    return found


def _project_physical(pi: np.ndarray) -> np.ndarray:
    """Clip the solver's round-off: each body's pseudo-inertia projected onto the PSD cone (eigenvalues >= 0)."""
    out = pi.copy()
    for i in range(pi.size // 10):
        J = pseudo_inertia(pi[10 * i:10 * i + 10])
        lam, V = np.linalg.eigh(J)
        if lam.min() < 0:
            J = (V * np.maximum(lam, 0)) @ V.T
            m, h = J[3, 3], J[:3, 3]
            Sig = J[:3, :3]
            Inertia = np.trace(Sig) * np.eye(3) - Sig
            out[10 * i:10 * i + 10] = [m, *h, Inertia[0, 0], Inertia[0, 1], Inertia[1, 1], Inertia[0, 2],
                                       Inertia[1, 2], Inertia[2, 2]]
    return out


def is_physical(pi: np.ndarray, tol: float = 1e-9) -> bool:
    """Every body's pseudo-inertia is PSD (to ``tol`` relative to its largest entry)."""
    for i in range(pi.size // 10):
        J = pseudo_inertia(pi[10 * i:10 * i + 10])
        if np.linalg.eigvalsh(J).min() < -tol * max(np.abs(J).max(), 1e-300):
            return False
    return True


# ---------------------------------------------------------------------------- validation and errors
def residuals(estimate: Estimate, data: IdentificationData, arm: RigidArm,
              preprocessing: Preprocessing | None = None) -> dict:
    """How well an estimate of :func:`flexible_ls` / :func:`physical_ls` predicts another data set.

    Returns
    -------
    dict
        ``relative``: ||A P̂ - b|| / ||b|| on the data (unweighted), ``rms``: RMS residual per equation type and
        joint [N m], ``motor_torque_rms``: RMS of u - û with û = Ĵm q̈2 + D̂m q̇2 + K̂s (q2 - q1) per joint.
    """
    _check(data, arm)
    s = prepare(data, preprocessing)
    fr = tuple(side for side in ("link", "motor") if estimate.has(f"coulomb_{side}"))
    system = _flexible_system(arm, s, fr)
    if system.names != estimate.names:
        raise ConfigError("residuals: the estimate's parameters are not those of this arm's flexible_ls problem")
    P = estimate.values
    r = system.A @ P - system.b
    rms = _residual_rms(system, P, arm.n)
    return {"relative": float(np.linalg.norm(r) / np.linalg.norm(system.b)), "rms": rms,
            "motor_torque_rms": rms["motor"]}


def relative_errors(estimate: Estimate, truth: dict) -> dict:
    """|p̂ - p| / |p| per joint / parameter for the groups of ``truth`` (:func:`flexarm.identify.experiment.truth`).

    A base parameter whose true value is below 1 % of the largest |π_b| is compared to that 1 % instead (a
    structurally zero or tiny combination, e.g. MY2 of the SCARA, has no meaningful relative error)."""
    out = {}
    for g in ("stiffness", "rotor_inertia", "motor_damping", "link_damping", "base_parameters"):
        if not estimate.has(g) or g not in truth:
            continue
        p = np.asarray(truth[g], dtype=float)
        floor = 1e-2 * np.abs(p).max() if g == "base_parameters" else 0.0
        denom = np.maximum(np.abs(p), floor)
        err = np.abs(estimate.group(g) - p)
        out[g] = np.where(denom > 0, err / np.where(denom > 0, denom, 1.0), err).tolist()
    return out
