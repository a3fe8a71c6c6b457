"""``simulate``: the sampled-data closed-loop runner (the sample grid, the closed loop, the kernel's run,
the Result; :mod:`flexarm.sim.kernel`)."""

from __future__ import annotations

import time

from flexarm.errors import ConfigError, DivergenceError
from flexarm.flexjoint.rigid_plant import as_plant
from flexarm.sim.kernel import Kernel, sample_grid
from flexarm.sim.loop import ClosedLoop
from flexarm.sim.result import Result
from flexarm.sim.sensors import Sensors
from flexarm.sim.sizing import MAX_SUBSTEPS


def simulate(plant, controller, reference, *, duration: float | None = None, sample_time: float = 0.002,
             sensors: Sensors | None = None, disturbances=(), observer=None, x0=None, substeps: int | None = None,
             method: str = "rk4", torque_limit=None, runaway: float = 1e6, on_divergence: str = "raise",
             progress: bool = False, max_substeps: int = MAX_SUBSTEPS) -> Result:
    """Run ``controller`` against ``plant`` following ``reference``.

    Parameters
    ----------
    plant : FlexibleJointArm, RigidPlant or RigidArm
        The truth (a RigidArm runs as ``RigidPlant(arm)``, the Ks -> ∞ limit (2.2.7), Python RK4). The
        controller never sees it: it gets a :class:`~flexarm.signals.Measurement` with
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
        An observer (:class:`flexarm.protocols.StateObserver`) run beside the law with its own declared
        measurements: reset at the first sample, then ``update(t_k, y_k, u(k-1))`` once per sample before
        the law (u(-1) = 0). Its estimate (from the measurements up to and including t_k) is logged as
        ``observer.q1_hat`` / ``observer.v1_hat`` and reaches the law of the same sample as the signals
        ``q1_hat`` / ``v1_hat`` if the law declares them in ``measures``.
    x0 : (4n,), optional
        Initial plant state; default: on the reference: q1 = q1d(0), v1 = q̇1d(0), q2 at the
        static equilibrium q1 + Ks⁻¹G(q1), v2 = v1.
    substeps : int, optional
        RK4 steps per sample; default sized from the plant's fastest mode along the reference
        (h·|λ|max ≤ 0.5, :mod:`flexarm.sim.sizing`).
    max_substeps : int
        Cap of the RK4 steps per sample (default :data:`flexarm.sim.sizing.MAX_SUBSTEPS` = 10 000): a plant
        that asks more is a ConfigError naming the joint that carries the fastest mode; above 100 per
        sample a RuntimeWarning says the plant is stiff for the sample time.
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

    Returns
    -------
    Result
        The run: states, torques, sensor outputs, logged internals, reference, end point and ``meta``
        (``meta["status"]``: "ok", or "diverged" with ``on_divergence="return"``, or "interrupted").

    Raises
    ------
    DivergenceError
        The state ran away or a torque was not finite (``on_divergence="raise"``); the partial Result is in
        its ``.result``.
    ConfigError
        Bad settings (each names the field and the value).

    Notes
    -----
    A run interrupted by Ctrl-C (KeyboardInterrupt) returns what it computed so far, with
    ``meta["status"] == "interrupted"``. A law (or observer, sensor chain) that raises: the exception
    propagates with the partial Result of the samples before in its ``.result`` (``meta["status"] ==
    "error"``, ``meta["error"]`` its time, type and message), as DivergenceError carries one; a law that
    computes with NaN or inf (:class:`~flexarm.errors.NonFiniteError`) has diverged, reported as a
    non-finite torque.

    The samples are t_k = k T, k = 0 .. floor(duration/T): a duration that is not a whole number of
    periods ends at the last sample before it (with a warning); a sample time longer than the duration
    and a sensor delay at least as long as the run are ConfigErrors.

    The law and the observer get read-only measurements and a read-only reference sample: writing into
    them raises ValueError (it cannot move the plant nor alter what the metrics are computed against).
    """
    if on_divergence not in ("raise", "return"):
        raise ConfigError(f"on_divergence must be 'raise' or 'return', got {on_divergence!r}")
    plant = as_plant(plant)  # a RigidArm runs as RigidPlant(arm)
    grid = sample_grid(reference, duration, sample_time)
    loop = ClosedLoop(plant, controller, reference, sample_time=grid.T, sensors=sensors or Sensors(),
                      disturbances=disturbances, observer=observer, substeps=substeps, method=method,
                      torque_limit=torque_limit, mode_configurations=grid.modes_q, max_substeps=max_substeps)
    kernel = Kernel(loop, grid, x0, runaway=runaway, progress=progress)
    wall = time.perf_counter()
    try:
        k_done, status, failure = kernel.run()
    except Exception as exc:  # the law (or observer, sensor chain) raised: keep what finished, in the exception
        k_done, status, failure = kernel.stopped_by(exc)
        if failure is None:
            partial = kernel.result(k_done, status, None, wall)[0]
            partial.meta["error"] = {"time": k_done * grid.T, "type": type(exc).__name__, "message": str(exc)}
            exc.result = partial  # as DivergenceError.result
            if hasattr(exc, "add_note"):  # Python >= 3.11
                exc.add_note(f"flexarm: raised at t = {k_done * grid.T:.4f} s (sample {k_done}); the partial "
                             f"Result of the {k_done} samples before is in this exception's .result")
            raise
    result, message = kernel.result(k_done, status, failure, wall)
    if failure is not None:
        if on_divergence == "raise":
            raise DivergenceError(message, time=result.meta["divergence"]["time"], joint=failure[2], result=result)
        result.meta["divergence"]["message"] = message
    return result
