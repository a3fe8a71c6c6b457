"""``simulate``: the sampled-data closed-loop runner."""

from __future__ import annotations

import time

import numpy as np

from flexarm.errors import ConfigError, DivergenceError
from flexarm.signals import SIGNALS, ReferenceSample
from flexarm.sim.loop import ClosedLoop
from flexarm.sim.result import REF_KEYS, Result
from flexarm.sim.sensors import Sensors


def simulate(plant, controller, reference, *, duration: float | None = None, sample_time: float = 0.002,
             sensors: Sensors | None = None, disturbances=(), observer=None, x0=None, substeps: int | None = None,
             method: str = "rk4", torque_limit=None, runaway: float = 1e6, on_divergence: str = "raise",
             progress: bool = False) -> Result:
    """Run ``controller`` against ``plant`` following ``reference``.

    Parameters
    ----------
    plant : FlexibleJointArm
        The truth. The controller never sees it: it gets a :class:`~flexarm.signals.Measurement` with
        only the signals it declares in ``measures`` (reading another raises MeasurementError).
    controller : Controller
        A sampled law (``measures``, ``reset``, ``__call__``, ``internals``), called every sample.
    reference : Reference
        ``reference(t)`` -> ReferenceSample with q1d and 4 derivatives (and the desired end point).
    duration : float, optional
        Simulated time [s]; default and maximum: ``reference.duration``.
    sample_time : float
        Control period T [s] (zero-order hold), default 2 ms as in the thesis.
    sensors : Sensors, optional
        Noise, quantisation, delay, differentiation and filters (default: ideal).
    disturbances : sequence
        Plant torque disturbances (:mod:`flexarm.flexjoint.disturbances`).
    observer : Observer, optional
        An observer run beside the law with its own declared measurements; its estimate is logged
        as ``observer.q1_hat`` / ``observer.v1_hat``.
    x0 : (4n,), optional
        Initial plant state; default: on the reference: q1 = q1d(0), v1 = q̇1d(0), q2 at the
        static equilibrium q1 + Ks⁻¹G(q1), v2 = v1.
    substeps : int, optional
        RK4 steps per sample; default sized from the plant's fastest mode along the reference
        (h·|λ|max ≤ 0.5).
    method : "rk4" or "reference"
        Fixed-step RK4 (fast) or scipy DOP853 at rtol 1e-10 (accuracy reference for tests).
    torque_limit : float or (n,), optional
        Motor torque saturation at link level [N m].
    runaway : float
        A state entry above this magnitude counts as divergence (as does any non-finite value).
    on_divergence : "raise" or "return"
        Raise :class:`DivergenceError` (carrying the partial Result in ``.result``) or return the
        partial Result with ``meta["status"] == "diverged"``.
    progress : bool
        Show a progress bar (tqdm) on long runs.

    A run interrupted by Ctrl-C (KeyboardInterrupt) returns what it computed so far, with
    ``meta["status"] == "interrupted"``.
    """
    if on_divergence not in ("raise", "return"):
        raise ConfigError(f"on_divergence must be 'raise' or 'return', got {on_divergence!r}")
    T_ref = float(reference.duration)
    duration = T_ref if duration is None else duration
    if not (isinstance(duration, (int, float)) and np.isfinite(duration) and duration > 0):
        raise ConfigError(f"duration must be a finite number > 0 [s], got {duration!r}")
    if duration > T_ref + 1e-9:
        raise ConfigError(f"duration {duration} s is longer than the reference ({T_ref} s)")
    loop = ClosedLoop(plant, controller, reference, sample_time=sample_time, sensors=sensors or Sensors(),
                      disturbances=disturbances, observer=observer, substeps=substeps, method=method,
                      torque_limit=torque_limit)
    n, T = plant.n, loop.T
    N = int(np.floor(duration / T + 1e-9)) + 1
    r0 = reference(0.0)
    x = plant.state(r0.q, r0.dq, None, r0.dq) if x0 is None else np.array(x0, dtype=float)
    if x.shape != (4 * n,) or not np.all(np.isfinite(x)):
        raise ConfigError(f"x0 must be a finite state of shape ({4 * n},), got shape {x.shape}")

    t = np.arange(N) * T
    X, U = np.empty((N, 4 * n)), np.empty((N, n))
    R = {key: np.empty((N, n)) for key in REF_KEYS}
    ee_ref = np.empty((N, 3)) if r0.x is not None else None
    Y = {s: np.empty((N, n)) for s in sorted(SIGNALS)}
    internals: dict[str, list] = {}
    bar = _progress(N) if progress else None
    status, failure, wall = "ok", None, time.perf_counter()
    k_done = 0
    _tabulate_reference(reference, t, R, ee_ref)
    try:
        for k in range(N):
            X[k] = x
            r = ReferenceSample(t[k], R["q"][k], R["dq"][k], R["ddq"][k], R["d3q"][k], R["d4q"][k],
                                None if ee_ref is None else ee_ref[k])
            u, y, r, est = loop.control(k, x, r, first=(k == 0))
            for s in Y:
                Y[s][k] = y[s]
            for name, val in _log_items(controller, est):
                internals.setdefault(name, []).append(np.array(val, dtype=float))
            U[k] = u
            k_done = k + 1
            bad = _divergence(u, 1e300)
            if bad is not None:
                status, failure = "diverged", (t[k], "u", bad, f"{loop.ctl_name} returned a non-finite torque")
                break
            if k == N - 1:
                break
            x_next = loop.advance(k, x, u)
            bad = _divergence(x_next, runaway)
            if bad is not None:
                why = "the plant state became non-finite or ran away"
                status, failure = "diverged", (t[k + 1], *_which(bad, n), why)
                break
            x = x_next
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt:  # Ctrl-C: keep what finished
        status = "interrupted"
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - wall
    result = _result(plant, controller, loop, t[:k_done], X[:k_done], U[:k_done],
                     {key: v[:k_done] for key, v in R.items()}, {s: v[:k_done] for s, v in Y.items()},
                     {name: np.stack(vals[:k_done]) for name, vals in internals.items()},
                     None if ee_ref is None else ee_ref[:k_done], status, wall)
    if failure is not None:
        t_fail, part, joint, why = failure
        jname = plant.arm.joint_names[joint]
        result.meta["divergence"] = {"time": float(t_fail), "joint": jname, "signal": part, "reason": why}
        msg = (f"simulation diverged at t = {t_fail:.4f} s: {why} ({part} of joint {jname!r}); "
               f"the last finite state at t = {result.t[-1]:.4f} s is kept in the partial result "
               f"({len(result.t)} samples)")
        if on_divergence == "raise":
            raise DivergenceError(msg, time=float(t_fail), joint=joint, result=result)
        result.meta["divergence"]["message"] = msg
    return result


def _tabulate_reference(reference, t, R, ee_ref) -> None:
    """Fill the reference arrays on the sample grid (vectorised when the reference offers ``sample``)."""
    if hasattr(reference, "sample"):
        table = reference.sample(t)
        for key in REF_KEYS:
            R[key][:] = table[key]
        if ee_ref is not None:
            ee_ref[:] = table["x"]
        return
    for k, tk in enumerate(t):
        r = reference(float(tk))
        for i, key in enumerate(REF_KEYS):
            R[key][k] = r.derivative(i)
        if ee_ref is not None:
            ee_ref[k] = r.x


def _log_items(controller, est):
    items = list(controller.internals().items()) if hasattr(controller, "internals") else []
    if est is not None:
        items += [("observer.q1_hat", est.q1), ("observer.v1_hat", est.v1)]
    return items


def _divergence(z: np.ndarray, bound: float) -> int | None:
    """Index of the first non-finite or runaway entry of z, or None (fast path: one max; NaN fails it)."""
    if np.abs(z).max() < bound:
        return None
    ok = np.isfinite(z) & (np.abs(z) < bound)
    if ok.all():
        return None
    return int(np.flatnonzero(~ok)[0])


def _which(idx: int, n: int) -> tuple[str, int]:
    """Index into x = (q1, v1, q2, v2) -> (signal name, joint index)."""
    return ("q1", "v1", "q2", "v2")[idx // n], idx % n


def _progress(total: int):
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return None
    return tqdm(total=total, unit="sample", desc="simulate", leave=False, mininterval=0.5)


def _result(plant, controller, loop, t, X, U, R, Y, internals, ee_ref, status, wall) -> Result:
    n = plant.n
    arm = plant.arm
    ee = np.array([arm.frame_position(q) for q in X[:, :n]]) if len(X) else np.zeros((0, 3))
    if ee_ref is None and len(X):
        ee_ref = np.array([arm.frame_position(q) for q in R["q"]])
    meta = {
        "plant": plant.name, "robot": arm.name, "controller": type(controller).__name__,
        "measures": sorted(loop.measures), "sample_time": loop.T, "substeps": loop.substeps,
        "fastest_mode": loop.fastest, "method": loop.method, "status": status, "wall_time": wall,
        "simulated_time": float(t[-1]) if len(t) else 0.0, "joint_names": list(arm.joint_names),
        "ee_frame": arm.ee_frame,
    }
    return Result(t=t, x=X, u=U, ref=R, y=Y, internals=internals, ee=ee, ee_ref=ee_ref, meta=meta)
