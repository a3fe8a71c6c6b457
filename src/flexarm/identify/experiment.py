"""Identification experiments on the simulated arm: an excitation run on a flexible plant under a stock
law, with realistic sensing, returned as an :class:`~flexarm.identify.data.IdentificationData`.

What is logged (the signals of :mod:`flexarm.identify.data`):

* ``q2`` the motor encoders (quantised by ``Sensors.motor_encoder_counts``), ``q1`` the link encoders
  (``link_encoder_counts``) when ``link_encoders=True``, ``v1``/``v2`` what the sensors deliver;
* ``u`` the motor torque the law applied (zero-order hold) plus white noise of std ``torque_noise`` [N m]
  per joint: the torque measured through the motor current;
* ``tau`` the joint torque Ks (q2 - q1) of the true state plus noise ``joint_torque_noise`` when
  ``joint_torque_sensors=True``;
* on noiseless runs (ideal sensors, no torque noise) ``a1``, ``a2``: the accelerations of the plant's own
  dynamics (2.2.5)-(2.2.6) at each logged state with the held torque, ẋ = f(x_k, u_k): exact, so the
  estimators on ``derivatives="exact"`` recover the parameters to rounding.

``meta["truth"]`` holds the plant's parameters (Ks, Jm, Dm, D, π_b) for the relative errors of the report.
"""

from __future__ import annotations

import numpy as np

from flexarm.errors import ConfigError
from flexarm.identify.data import IdentificationData
from flexarm.sim import Sensors, simulate

#: Default counts per revolution of the motor encoders (a 17-bit absolute encoder).
MOTOR_ENCODER_COUNTS = 2**17
#: Default counts per revolution of the link encoders (a 20-bit absolute encoder).
LINK_ENCODER_COUNTS = 2**20
#: Default motor-torque noise as a fraction of each joint's URDF effort limit (current-sensor noise).
TORQUE_NOISE = 2e-3
#: Default sample time of an identification experiment [s] (1 kHz).
SAMPLE_TIME = 1e-3


def realistic_sensors(plant, *, seed: int = 0, link_encoders: bool = True) -> Sensors:
    """Encoder quantisation only (:data:`~flexarm.identify.experiment.MOTOR_ENCODER_COUNTS` per motor revolution
    through the gear ratio, :data:`~flexarm.identify.experiment.LINK_ENCODER_COUNTS` per link revolution): velocities
    are formed by the estimators from positions."""
    return Sensors(motor_encoder_counts=MOTOR_ENCODER_COUNTS if plant.gear_ratio is not None else None,
                   link_encoder_counts=LINK_ENCODER_COUNTS if link_encoders else None, seed=seed)


def default_torque_noise(plant) -> np.ndarray:
    """:data:`TORQUE_NOISE` × the URDF effort limit per joint [N m] (1 N m where the URDF has none)."""
    eff = np.array(plant.arm.model.effortLimit, dtype=float)[: plant.n]
    eff = np.where(np.isfinite(eff) & (eff > 0) & (eff < 1e6), eff, 500.0)
    return TORQUE_NOISE * eff


def truth(plant) -> dict:
    """The parameters a simulated experiment should give back (lists, for JSON)."""
    base = plant.arm.base_parameters()
    return {"stiffness": plant.stiffness.tolist(), "rotor_inertia": plant.rotor_inertia.tolist(),
            "motor_damping": plant.motor_damping.tolist(), "link_damping": plant.link_damping.tolist(),
            "base_parameters": base.project(plant.arm.pi).tolist(), "base_names": list(base.names)}


def run_experiment(plant, reference, *, law=None, sample_time: float = SAMPLE_TIME, sensors: Sensors | None = None,
                   torque_noise=None, link_encoders: bool = True, joint_torque_sensors: bool = False,
                   joint_torque_noise=None, disturbances=(), duration: float | None = None,
                   seed: int = 0) -> IdentificationData:
    """Run ``reference`` on ``plant`` in the sampled-data simulator and return the logged data set.

    Parameters
    ----------
    plant : FlexibleJointArm
        The truth (e.g. ``with_drives(flexarm.load("panda"))`` or ``thesis.scara2()``).
    reference : Reference
        The excitation (:func:`~flexarm.identify.excitation.design_excitation`'s, or any reference).
    law : Controller, optional
        The stock law tracking it; default :meth:`flexarm.control.PDGravity.default` of the plant (motor PD
        with gravity compensation, gains from the model and the sample time).
    sample_time : float
        T [s] of the law and of the log (default 1 ms).
    sensors : Sensors, optional
        Default :func:`realistic_sensors`; ``Sensors()`` for ideal sensing.
    torque_noise : float or (n,), optional
        Std [N m] of the motor-torque measurement noise; default :func:`default_torque_noise` when the
        sensors are not ideal, else 0.
    link_encoders, joint_torque_sensors : bool
        Log ``q1`` (and ``v1``) / ``tau``.
    joint_torque_noise : float or (n,), optional
        Std [N m] of the joint-torque sensors (default: as ``torque_noise``).
    disturbances : sequence
        Plant disturbances (e.g. :class:`flexarm.flexjoint.CoulombFriction`).
    duration : float, optional
        Default the reference's duration.
    seed : int
        Seed of the torque noise.

    Returns
    -------
    IdentificationData
        With ``meta["truth"]`` (:func:`truth`), ``meta["exact"]`` (accelerations are exact) and
        ``meta["bandwidth"]`` (the reference's, when it has one) [Hz].
    """
    from flexarm.control import PDGravity

    if plant.__class__.__name__ != "FlexibleJointArm":
        raise ConfigError(f"run_experiment needs a FlexibleJointArm, got {type(plant).__name__}")
    sensors = realistic_sensors(plant, seed=seed, link_encoders=link_encoders) if sensors is None else sensors
    ideal = sensors.start(plant, sample_time).ideal
    if law is None:
        law = PDGravity.default(plant, sample_time=sample_time, reference=reference)
    res = simulate(plant, law, reference, duration=duration, sample_time=sample_time, sensors=sensors,
                   disturbances=disturbances)
    n = plant.n
    rng = np.random.default_rng(seed + 7919)
    noise = (np.zeros(n) if ideal else default_torque_noise(plant)) if torque_noise is None \
        else np.broadcast_to(np.asarray(torque_noise, dtype=float), (n,))
    u = res.u + noise * rng.standard_normal(res.u.shape)
    signals = {"q2": res.y["q2"], "v2": res.y["v2"], "u": u}
    if link_encoders:
        signals.update(q1=res.y["q1"], v1=res.y["v1"])
    if joint_torque_sensors:
        jt_noise = noise if joint_torque_noise is None else np.broadcast_to(np.asarray(joint_torque_noise, float), (n,))
        signals["tau"] = plant.spring_torque(res.q1, res.q2) + jt_noise * rng.standard_normal(res.u.shape)
    exact = ideal and not np.any(noise) and (joint_torque_noise is None or not np.any(joint_torque_noise))
    if exact:
        xdot = np.array([plant.dynamics(x, uk, float(tk), disturbances) for x, uk, tk in zip(res.x, res.u, res.t,
                                                                                              strict=True)])
        signals.update(v1=res.v1, v2=res.v2, a1=xdot[:, n:2 * n], a2=xdot[:, 3 * n:])
        if link_encoders:
            signals["q1"] = res.q1
        signals["q2"] = res.q2
    meta = {"source": f"simulated: {plant.name}", "truth": truth(plant), "exact": bool(exact), "zero_order_hold": True,
            "torque_noise": np.asarray(noise).tolist(), "sensors": repr(sensors), "status": res.status}
    if hasattr(reference, "bandwidth"):
        meta["bandwidth"] = float(reference.bandwidth)
    return IdentificationData(t=res.t, joint_names=plant.arm.joint_names, sample_time=sample_time, meta=meta,
                              **signals)
