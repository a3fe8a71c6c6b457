"""One period of the sampled-data closed loop, shared by the simulator and the stability check.

Per sample k (t_k = k T):  sensors -> observer update (measurement of t_k, u(k-1)) -> Measurement
(only the declared signals, with the observer's estimate as ``q1_hat``/``v1_hat`` if declared) ->
controller -> saturation -> plant integrated over [t_k, t_k + T] with u held (zero-order hold):
:meth:`ClosedLoop.measure`, :meth:`ClosedLoop.decide` and :meth:`ClosedLoop.advance`, one after the
other in :meth:`ClosedLoop.period` (the map :func:`flexarm.analysis.sampled_stability` linearises).
:mod:`flexarm.sim.kernel` runs the same pieces along a whole sample grid for ``simulate`` and
``simulate_batch``. What the law and the observer receive is read-only (:mod:`flexarm.protocols`).

The plant is integrated by fixed-step RK4 (:func:`rk4`, or its compiled twin) with ``substeps`` steps
per sample (sized from the fastest mode of the linearised plant unless given), or by an adaptive
high-accuracy reference integrator (``method="reference"``: scipy DOP853, rtol 1e-10) for checking the
fixed-step results.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from flexarm.errors import ConfigError, NonFiniteError
from flexarm.signals import ESTIMATES, LAW_SIGNALS, SIGNALS, Measurement, ReferenceSample
from flexarm.sim._native import native_plant
from flexarm.sim.sizing import (
    MAX_SUBSTEPS,
    RK4_STEP_FACTOR,  # noqa: F401  (re-exported: flexarm.sim.loop.RK4_STEP_FACTOR)
    linearised_stack,
    linearised_stacks,
    magnitudes,
    one_blas_thread,
    sizing_magnitude,
    sizing_magnitudes,
    substep_count,
)
from flexarm.validation import check_sample_time, check_time  # noqa: F401  (check_time re-exported)

# RK4_STEP_FACTOR: the step is chosen so that h·|λ|max <= RK4_STEP_FACTOR (see flexarm.sim.sizing)


def mode_times(reference, points: int = 16) -> np.ndarray:
    """The instants [s] at which :func:`fastest_mode` linearises the plant along ``reference``."""
    return np.linspace(0.0, reference.duration, points)


def mode_points(reference, points: int = 16) -> np.ndarray:
    """q1d (P, n) [rad] of ``reference`` at :func:`mode_times` (one ``reference.sample`` call when it has one)."""
    ts = mode_times(reference, points)
    if hasattr(reference, "sample"):
        return np.asarray(reference.sample(ts)["q"], dtype=float)
    return np.array([reference(float(t)).q for t in ts], dtype=float)


def fastest_mode(plant, reference=None, points: int = 16, *, configurations=None, method: str = "auto",
                 sample_time: float | None = None) -> float:
    """max |λ| [1/s] of the linearised plant over ``points`` configurations of the reference.

    Parameters
    ----------
    plant : FlexibleJointArm or RigidPlant
        The plant; a RigidPlant sizes its own rigid linearisation.
    reference : Reference, optional
        Tabulated at :func:`mode_times` (``reference.sample`` when it has one).
    points : int
        Number of instants along the reference.
    configurations : (P, n), optional
        The link angles q1d [rad] at those instants, when the caller has already tabulated them (the
        simulator does, in the same ``sample`` call as its sample grid).
    method : "auto", "exact" or "largest"
        "exact": all eigenvalues of the stacked 4n × 4n state matrices (one LAPACK call; the same numbers
        as ``max(plant.modes(q).fastest)``); "largest": the largest-magnitude eigenvalue only (ARPACK,
        O(n²) per iteration, equal to the exact value to ~1e-14 relative); "auto": exact up to
        :data:`flexarm.sim.sizing.EXACT_MODES_MAX_JOINTS` joints, so every run of a catalog arm keeps its
        step size bit for bit, largest above (a 200-link chain in about a second). Single-threaded BLAS.
    sample_time : float, optional
        T [s] of the run being sized: then only the points that can change the substep count
        ceil(T·|λ|max/RK4_STEP_FACTOR) are computed by ``method``, the others settled by a rigorous upper
        bound (:func:`flexarm.sim.sizing.sizing_magnitude`): the same substep count, the value the max
        over the points computed (what :class:`ClosedLoop` sizes its step with).
    """
    qs = mode_points(reference, points) if configurations is None else np.asarray(configurations, float)
    if getattr(plant, "rigid", False):  # a RigidPlant (no joint springs): its own rigid linearisation
        with one_blas_thread():
            return plant.fastest_mode(qs)
    if sample_time is not None:
        return sizing_magnitude(*linearised_stack(plant, qs), float(sample_time), method=method)[0]
    return float(magnitudes(*linearised_stack(plant, qs), method=method).max())


def fastest_modes(plants, configurations, sample_time: float, method: str = "auto") -> list[float]:
    """``fastest_mode(plant, configurations=configurations, sample_time=sample_time, method=method)`` of every
    plant [1/s], the flexible plants sized together (:func:`flexarm.sim.sizing.linearised_stacks`: the link
    terms once per arm; :func:`flexarm.sim.sizing.sizing_magnitudes`: stacked calls): the same values bit for
    bit, what :func:`flexarm.sim.simulate_batch` hands each :class:`ClosedLoop`."""
    qs = np.asarray(configurations, float)
    flexible = [b for b, plant in enumerate(plants) if not getattr(plant, "rigid", False)]
    sized = dict(zip(flexible, sizing_magnitudes(linearised_stacks([plants[b] for b in flexible], qs),
                                                 float(sample_time), method=method), strict=True))
    return [sized[b][0] if b in sized else fastest_mode(plant, configurations=qs, method=method,
                                                        sample_time=sample_time)
            for b, plant in enumerate(plants)]


def rk4(f, t: float, x: np.ndarray, u: np.ndarray, h: float, m: int) -> np.ndarray:
    """m classical RK4 steps of size h of ẋ = f(t, x, u) with u held (zero-order hold)."""
    for i in range(m):
        ti = t + i * h
        k1 = f(ti, x, u)
        k2 = f(ti + 0.5 * h, x + (0.5 * h) * k1, u)
        k3 = f(ti + 0.5 * h, x + (0.5 * h) * k2, u)
        k4 = f(ti + h, x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    return x


def measurement(t: float, values: dict, source: str) -> Measurement:
    """``Measurement(t, values, source=source)``, built for the hot loop: the declared signals are also
    set as instance attributes, so reading ``y.q2`` is a plain attribute lookup (reading an undeclared
    signal still goes through ``Measurement.__getattr__`` and raises MeasurementError)."""
    meas = _new(Measurement)
    meas.__dict__ = {"t": t, "values": values, "source": source, **values}
    return meas


_new = object.__new__


def readonly(a) -> np.ndarray:
    """A read-only float view of ``a`` (no copy when ``a`` is already a float array): what a law or an
    observer is handed, so that writing into it raises ValueError instead of moving the plant."""
    view = np.asarray(a, dtype=float).view()
    view.flags.writeable = False
    return view


def readonly_sample(r: ReferenceSample) -> ReferenceSample:
    """``r`` with read-only arrays (a law cannot rewrite the reference the metrics are computed against)."""
    return ReferenceSample(r.t, *(readonly(a) for a in r[1:6]), None if r.x is None else readonly(r.x))


_F64 = np.dtype(np.float64)


def as_torque(u, name: str) -> np.ndarray:
    """A law's output as a float64 array (unchecked shape); ConfigError naming the law ``name`` for complex,
    boolean or non-numeric torques (``np.asarray(u, dtype=float)`` would keep only the real part, with a
    warning). A float64 array passes as it is (one type and one dtype test)."""
    if type(u) is np.ndarray and u.dtype is _F64:
        return u
    raw = np.asarray(u)
    if raw.dtype.kind not in "fiu":
        what = {"c": "complex", "b": "boolean"}.get(raw.dtype.kind, "non-numeric")
        raise ConfigError(f"{name} returned {what} torques {u!r}: a motor torque is real [N m]")
    return raw.astype(np.float64, copy=False)


class ClosedLoop:
    """The plant, the law, the sensors (and an optional observer) advanced one sample at a time."""

    def __init__(self, plant, controller, reference, *, sample_time: float, sensors, disturbances=(),
                 observer=None, substeps: int | None = None, method: str = "rk4", torque_limit=None,
                 mode_configurations=None, max_substeps: int = MAX_SUBSTEPS, fastest: float | None = None):
        n = plant.n
        check_sample_time(sample_time)
        if getattr(reference, "n", n) != n:
            raise ConfigError(f"the reference has {reference.n} joints, the plant {n}")
        for who, obj, allowed in (("controller", controller, LAW_SIGNALS), ("observer", observer, SIGNALS)):
            if obj is None:
                continue
            measures = getattr(obj, "measures", None)
            if measures is None or not set(measures) <= allowed:
                raise ConfigError(f"{who} {type(obj).__name__} must declare `measures` ⊆ {sorted(allowed)}, "
                                  f"got {measures!r}")
        if observer is None and set(controller.measures) & ESTIMATES:
            raise ConfigError(f"controller {type(controller).__name__} declares "
                              f"{sorted(set(controller.measures) & ESTIMATES)}, the estimates of a side observer, "
                              f"but no observer is given: pass simulate(..., observer=...)")
        max_T = getattr(controller, "max_sample_time", None)
        if max_T is not None and sample_time > max_T * (1 + 1e-12):
            raise ConfigError(f"{type(controller).__name__} declares it cannot run slower than "
                              f"max_sample_time = {max_T} s; sample_time = {sample_time} s")
        if method not in ("rk4", "reference"):
            raise ConfigError(f"method must be 'rk4' or 'reference', got {method!r}")
        if substeps is not None and (int(substeps) != substeps or substeps < 1):
            raise ConfigError(f"substeps must be a positive integer, got {substeps!r}")
        self.plant, self.controller, self.reference, self.observer = plant, controller, reference, observer
        self.T, self.n, self.method = float(sample_time), n, method
        self.disturbances = tuple(disturbances)
        self.f = plant.vector_field(self.disturbances)
        # a RigidPlant keeps its motor copy (q2, v2) equal to the link (q1, v1) after every step
        self.constrain = plant.constrain if getattr(plant, "rigid", False) else None
        # The compiled RK4 step (same results as ``rk4`` over ``self.f``) in the plain case; None otherwise.
        self.native = native_plant(plant, self.disturbances) if method == "rk4" else None
        self.sensors = sensors
        self.chain = sensors.start(plant, self.T)
        qs = mode_points(reference) if mode_configurations is None else np.asarray(mode_configurations, float)
        # the fastest mode at qs sized for T: given when the caller sized many plants at once (fastest_modes)
        self.fastest = fastest_mode(plant, configurations=qs, sample_time=self.T) if fastest is None \
            else float(fastest)
        # capped (ConfigError naming the joint), a warning when stiff for T: flexarm.sim.sizing
        self.substeps = substep_count(plant, self.T, self.fastest, qs, substeps=substeps, max_substeps=max_substeps,
                                      fastest_at=lambda q: fastest_mode(plant, configurations=[q]),
                                      checked=method == "rk4")
        self.limit = None
        if torque_limit is not None:
            lim = np.asarray(torque_limit, dtype=float)
            if lim.shape not in ((), (n,)):
                raise ConfigError(f"torque_limit must be a scalar or ({n},), got shape {lim.shape}")
            lim = np.broadcast_to(lim, (n,)).copy()
            if not np.all(np.isfinite(lim)) or np.any(lim <= 0):
                raise ConfigError(f"torque_limit must be finite and > 0 per joint, got {torque_limit!r}")
            self.limit = lim
        self.ctl_name = type(controller).__name__
        self.obs_name = type(observer).__name__ if observer is not None else None
        self.measures = frozenset(controller.measures)
        self.obs_measures = frozenset(observer.measures) if observer is not None else frozenset()
        self._ctl_keys = tuple(sorted(self.measures))
        self._obs_keys = tuple(sorted(self.obs_measures))
        self._est_keys = tuple(sorted(self.measures & ESTIMATES))
        #: the sensor signals the loop must deliver (the estimates come from the observer)
        self.needed = frozenset((self.measures - ESTIMATES) | self.obs_measures)
        #: u(k-1), the torque held over the last interval: the side observer's input at sample k
        self.u_held = readonly(np.zeros(n))

    def measure(self, x: np.ndarray) -> dict:
        """What the sensor chain delivers for the plant state x (4n,) at this sample: every signal of
        :data:`flexarm.signals.SIGNALS`, each a read-only (n,) array (the chain's memory moves on)."""
        n = self.n
        return self.chain.measure(x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:])

    def period(self, k: int, x: np.ndarray, r=None) -> np.ndarray:
        """One sample period from the plant state x at t_k: measure, decide, advance; returns x(t_{k+1})
        (4n,). ``r`` is the reference sample at t_k (evaluated here if None); the law and the observer are
        reset at k = 0."""
        r = readonly_sample(self.reference(k * self.T)) if r is None else r
        u, _ = self.decide(k, self.measure(x), r, first=(k == 0))
        return self.advance(k, x, u)

    def law(self, t: float, y: dict, r, *, first: bool) -> np.ndarray:
        """u = controller(t, Measurement of ``y``, r) [N m] (n,), float64, checked for shape; ``y`` holds
        exactly the declared signals (read-only arrays). At the first sample the law is reset first."""
        meas = _new(Measurement)  # = measurement(t, y, name), inline: this is the hot path of every run
        meas.__dict__ = {"t": t, "values": y, "source": self.ctl_name, **y}
        if first:
            self.controller.reset(t, meas, r)
        u = as_torque(self.controller(t, meas, r), self.ctl_name)
        if u.shape != (self.n,):
            raise ConfigError(f"{self.ctl_name} returned u of shape {u.shape}, expected ({self.n},)")
        return u

    def decide(self, k: int, y: dict, r, *, first: bool):
        """Observer, law and saturation at sample k from the sensor values ``y`` (a dict holding at least
        the declared signals, read-only arrays); returns (u, estimate). At the first sample the law and
        the observer are reset. The observer is updated first, with y and u(k-1) (zeros at k = 0); its
        estimate reaches the law as ``q1_hat``/``v1_hat`` when the law declares them."""
        t = k * self.T
        est = None
        observer = self.observer
        if observer is not None:
            if first:
                reset = getattr(observer, "reset", None)
                if reset is not None:
                    reset()
                self.u_held = readonly(np.zeros(self.n))
            est = observer.update(t, measurement(t, {s: y[s] for s in self._obs_keys}, self.obs_name), self.u_held)
            if self._est_keys:
                hat = {"q1_hat": est.q1, "v1_hat": est.v1}
                y = {**y, **{s: readonly(hat[s]) for s in self._est_keys}}
        u = self.law(t, {s: y[s] for s in self._ctl_keys}, r, first=first)
        if self.limit is not None:
            u = np.clip(u, -self.limit, self.limit)
        if observer is not None:
            self.u_held = readonly(np.array(u))
        return u, est

    def advance(self, k: int, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The plant state at t_{k+1} from x at t_k with u held."""
        t, T = k * self.T, self.T
        try:
            if self.method == "reference":
                f = lambda tt, z: self.plant.dynamics(z, u, tt, self.disturbances)  # noqa: E731
                # A non-finite derivative at t_k makes DOP853's first step NaN and it never returns; a failed
                # solve stops early at some t < t_k + T. Both are divergence: report a non-finite state.
                if not np.all(np.isfinite(f(t, x))):
                    return np.full_like(x, np.nan)
                sol = solve_ivp(f, (t, t + T), x, method="DOP853", rtol=1e-10, atol=1e-12)
                x_next = sol.y[:, -1] if sol.success else np.full_like(x, np.nan)
            elif self.native is not None:
                return self.native.rk4(x, u, T / self.substeps, self.substeps)[0]
            else:
                x_next = rk4(self.f, t, x, u, T / self.substeps, self.substeps)
        except NonFiniteError:  # a checked model call saw an intermediate state leave the finite numbers
            return np.full_like(x, np.nan)  # divergence, reported by the caller like any non-finite state
        return x_next if self.constrain is None else self.constrain(x_next)

    # --- memory of the loop, as one vector (for the sampled-data stability check)
    def _holders(self) -> list:
        return [obj for obj in (self.chain, self.controller, self.observer)
                if obj is not None and hasattr(obj, "memory")]

    def memory(self) -> np.ndarray:
        """The loop's memory between samples as one vector: the sensor chain's, the law's and the observer's
        ``memory()`` (:mod:`flexarm.protocols`), then the held torque u(k) the observer receives next."""
        parts = [np.asarray(obj.memory(), dtype=float).ravel() for obj in self._holders()]
        if self.observer is not None:
            parts.append(self.u_held)
        return np.concatenate(parts) if parts else np.zeros(0)

    def set_memory(self, z: np.ndarray) -> None:
        """Restore :meth:`memory`."""
        i = 0
        for obj in self._holders():
            size = np.asarray(obj.memory()).size
            obj.set_memory(z[i:i + size])
            i += size
        if self.observer is not None:
            self.u_held = readonly(np.array(z[i:i + self.n]))
