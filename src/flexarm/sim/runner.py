"""``simulate``: the sampled-data closed-loop runner."""

from __future__ import annotations

import time

import numpy as np

from flexarm.errors import ConfigError, DivergenceError
from flexarm.signals import SIGNALS, Measurement, ReferenceSample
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
    # Hot loop: buffers preallocated, validation done once above. With ideal sensors the law reads views
    # of the state row (what the sensor chain would hand it) and Y is filled from X after the loop; with
    # the compiled plant step the next state is written straight into X[k + 1] (divergence checked in C++).
    native, chain = loop.native, loop.chain
    ideal = chain.ideal
    need_a2 = "a2" in loop.needed
    s1, s2, s3, s4 = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n), slice(3 * n, 4 * n)
    views = [(sig, sl) for sig, sl in zip(("q1", "v1", "q2", "v2"), (s1, s2, s3, s4), strict=True)
             if sig in loop.needed]
    new, asarray = object.__new__, np.asarray
    direct = ideal and observer is None and set(loop._ctl_keys) == loop.needed
    ctl_name, shape_u, limit = loop.ctl_name, (n,), loop.limit
    Rq, Rdq, Rddq, Rd3q, Rd4q = (R[key] for key in REF_KEYS)
    from flexarm.control._common import Law

    # a law that logs nothing (Law's default internals) is not asked every sample
    silent = getattr(type(controller), "internals", None) is Law.internals
    logs = (hasattr(controller, "internals") and not silent) or observer is not None
    h, m = T / loop.substeps, loop.substeps
    X[0] = x
    if native is not None:
        advance = native.bind(X, U, h, m, runaway)
    internals_of = getattr(controller, "internals", None)
    try:
        for k in range(N):
            xk = X[k]
            r = new(ReferenceSample)  # ReferenceSample(t[k], q, dq, ddq, d3q, d4q, x) without the frozen __init__
            r.__dict__.update({"t": t[k], "q": Rq[k], "dq": Rdq[k], "ddq": Rddq[k], "d3q": Rd3q[k], "d4q": Rd4q[k],
                               "x": None if ee_ref is None else ee_ref[k]})
            if ideal:
                y = {sig: xk[sl] for sig, sl in views}
                if need_a2:
                    y["a2"] = np.zeros(n) if k == 0 else (xk[s4] - X[k - 1, s4]) / T  # (5.7)
            else:
                y = chain.measure(xk[s1], xk[s2], xk[s3], xk[s4])
                for sig in Y:
                    Y[sig][k] = y[sig]
            if direct:  # loop.decide inlined (ideal sensors, no observer: y holds exactly the law's signals)
                tk = k * T
                meas = new(Measurement)  # as loop.measurement builds it
                meas.__dict__ = {**y, "t": tk, "values": y, "source": ctl_name}
                if k == 0:
                    controller.reset(tk, meas, r)
                u = asarray(controller(tk, meas, r), dtype=float)
                if u.shape != shape_u:
                    raise ConfigError(f"{ctl_name} returned u of shape {u.shape}, expected ({n},)")
                if limit is not None:
                    u = np.clip(u, -limit, limit)
                est = None
            else:
                u, est = loop.decide(k, y, r, first=(k == 0))
            if logs:
                items = internals_of() if internals_of is not None else None
                if items or est is not None:
                    for name, val in _log_items(items, est):
                        internals.setdefault(name, []).append(np.array(val, dtype=float))
            U[k] = u
            k_done = k + 1
            if native is not None:  # checks U[k], steps into X[k + 1] (if any) and checks it, in C++
                code = advance(k)
                if code >= 4 * n:
                    status, failure = "diverged", (t[k], "u", code - 4 * n,
                                                   f"{loop.ctl_name} returned a non-finite torque")
                    break
                if k == N - 1:
                    break
                bad = None if code < 0 else code
            else:
                bad = _divergence(u, 1e300)
                if bad is not None:
                    status, failure = "diverged", (t[k], "u", bad, f"{loop.ctl_name} returned a non-finite torque")
                    break
                if k == N - 1:
                    break
                x_next = loop.advance(k, xk, u)
                bad = _divergence(x_next, runaway)
                if bad is None:
                    X[k + 1] = x_next
            if bad is not None:
                why = "the plant state became non-finite or ran away"
                status, failure = "diverged", (t[k + 1], *_which(bad, n), why)
                break
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt:  # Ctrl-C: keep what finished
        status = "interrupted"
    if bar is not None:
        bar.close()
    if ideal and k_done:
        _ideal_signals(X[:k_done], Y, n, T)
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


def _ideal_signals(X, Y, n, T) -> None:
    """What ideal sensors deliver along X (same arithmetic as SensorChain.measure, vectorised)."""
    k = len(X)
    for i, sig in enumerate(("q1", "v1", "q2", "v2")):
        Y[sig][:k] = X[:, i * n:(i + 1) * n]
    v2 = X[:, 3 * n:]
    Y["a2"][0] = 0.0
    Y["a2"][1:k] = (v2[1:] - v2[:-1]) / T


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


def _log_items(internals, est):
    items = list(internals.items()) if internals else []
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
    native = loop.native
    if native is not None:  # same Pinocchio FK calls, one C loop
        ee = native.frame_positions(X[:, :n], arm._ee)
        if ee_ref is None and len(X):
            ee_ref = native.frame_positions(R["q"], arm._ee)
    else:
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
