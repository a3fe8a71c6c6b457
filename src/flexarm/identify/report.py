"""Outputs of an identification: the identified :class:`~flexarm.FlexibleJointArm`, a report (estimates with their
standard deviations, residuals, validation on a second trajectory, relative errors when the truth is known, a
plot) and the whole chain design -> experiment -> estimate -> validate on a simulated arm (:func:`simulated_chain`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError
from flexarm.identify.data import IdentificationData
from flexarm.identify.estimators import (
    Estimate,
    Preprocessing,
    flexible_ls,
    is_physical,
    physical_ls,
    prepare,
    relative_errors,
    residuals,
)


def identified_plant(estimate: Estimate, arm: RigidArm, *, gear_ratio=None, name: str | None = None):
    """The :class:`~flexarm.FlexibleJointArm` of an estimate of :func:`~flexarm.identify.flexible_ls` /
    :func:`~flexarm.identify.physical_ls`.

    The link side is ``arm.with_dynamic_parameters(estimate.pi)`` (same kinematics, the identified inertial
    parameters; the non-identifiable part of π is the URDF's, corrected to K π = π̂_b); Ks, Jm, D, Dm are the
    estimates (a link or motor damping within rounding of zero, |x| <= 3 std, is set to 0). Coulomb friction
    estimates are not part of the model (pass them to the simulator as
    :class:`flexarm.flexjoint.CoulombFriction`).

    Raises
    ------
    ConfigError
        The estimate has no link side or its π is not physically consistent (use :func:`physical_ls`), or a
        stiffness or rotor inertia is not positive.
    """
    from flexarm.flexjoint import FlexibleJointArm

    if estimate.pi is None or not estimate.has("stiffness") or not estimate.has("rotor_inertia"):
        raise ConfigError(f"identified_plant needs a flexible_ls or physical_ls estimate, got {estimate.method}")
    if not is_physical(estimate.pi, tol=1e-8):
        raise ConfigError(f"the {estimate.method} estimate's inertial parameters are not physically consistent: use "
                          "physical_ls for the model")
    values = {}
    for g in ("stiffness", "rotor_inertia", "link_damping", "motor_damping"):
        v, s = estimate.group(g).copy(), estimate.group_std(g)
        if g in ("link_damping", "motor_damping"):
            tiny = (v < 0) & (np.abs(v) <= 3 * np.nan_to_num(s, nan=0.0) + 1e-9 * max(np.abs(v).max(), 1e-300))
            v[tiny] = 0.0
        bad = np.flatnonzero(v <= 0) if g in ("stiffness", "rotor_inertia") else np.flatnonzero(v < 0)
        if bad.size:
            j = int(bad[0])
            raise ConfigError(f"identified {g} of joint {arm.joint_names[j]!r} is {v[j]:.4g}: not physical "
                              "(use physical_ls, or a richer excitation)")
        values[g] = v
    link = arm.with_dynamic_parameters(estimate.pi, name=f"{arm.name} (identified)")
    return FlexibleJointArm(link, stiffness=values["stiffness"], rotor_inertia=values["rotor_inertia"],
                            link_damping=values["link_damping"], motor_damping=values["motor_damping"],
                            gear_ratio=gear_ratio, name=name or f"{arm.name} identified")


@dataclass(frozen=True, eq=False)
class IdentificationReport:
    """Estimates, validation and (for simulated data) relative errors of one identification.

    Attributes
    ----------
    estimates : dict
        {method: Estimate}: ``"wls"`` (or ``"ls"``) and ``"physical"``.
    validation : dict
        {method: :func:`~flexarm.identify.residuals` on the validation data set} (empty without one).
    relative_error : dict
        {method: {group: list}} when the data carry the truth (``meta["truth"]``), else empty.
    data, validation_data : IdentificationData
    arm : RigidArm
    timings : dict
        Seconds per estimator.
    """

    estimates: dict
    validation: dict
    relative_error: dict
    data: IdentificationData
    validation_data: IdentificationData | None
    arm: RigidArm
    timings: dict = field(default_factory=dict)

    @property
    def best(self) -> Estimate:
        """The physically consistent estimate (the one a model is built from)."""
        return self.estimates["physical"]

    def plant(self, gear_ratio=None):
        """The identified FlexibleJointArm (:func:`identified_plant` of :attr:`best`)."""
        return identified_plant(self.best, self.arm, gear_ratio=gear_ratio)

    def to_dict(self) -> dict:
        """JSON-ready: ``estimates`` (values and std per group and method), ``validation``, ``relative_error``
        (of the physically consistent estimate: keys ``stiffness``, ``rotor_inertia``, ``base_parameters``, ...),
        ``relative_error_by_method``, ``condition``, ``samples``, ``timings``."""
        out = {"robot": self.arm.name, "joints": list(self.arm.joint_names), "samples": self.data.N,
               "sample_time": self.data.sample_time, "source": self.data.meta.get("source"),
               "estimates": {m: e.as_dict() for m, e in self.estimates.items()},
               "condition": {m: e.condition for m, e in self.estimates.items()},
               "status": {m: e.settings.get("status", "ok") for m, e in self.estimates.items()},
               "validation": self.validation, "timings": self.timings}
        if self.relative_error:
            out["relative_error"] = self.relative_error["physical"]
            out["relative_error_by_method"] = self.relative_error
        return out

    def text(self) -> str:
        """A plain-text table of the physically consistent and LS estimates."""
        phys = self.best
        ls_key = next(k for k in self.estimates if k != "physical")
        ls = self.estimates[ls_key]
        lines = [f"identification of {self.arm.name}: {self.data.N} samples at {1 / self.data.sample_time:g} Hz "
                 f"({self.data.meta.get('source', 'data')})",
                 f"{'parameter':14s} {'physical':>13s} {ls_key:>13s} {'std':>11s}" +
                 (f" {'truth':>13s}" if self.relative_error else "")]
        truth = self.data.meta.get("truth") if self.relative_error else None
        flat_truth = {}
        if truth:
            for g in ("stiffness", "base_parameters", "link_damping", "rotor_inertia", "motor_damping"):
                idx = [i for i, gg in enumerate(ls.groups) if gg == g]
                flat_truth.update({ls.names[i]: v for i, v in zip(idx, truth[g], strict=True)})
        for i, name in enumerate(ls.names):
            row = f"{name:14s} {phys.values[i]:13.6g} {ls.values[i]:13.6g} {ls.std[i]:11.3g}"
            if truth:
                row += f" {flat_truth.get(name, float('nan')):13.6g}"
            lines.append(row)
        for m, v in self.validation.items():
            lines.append(f"validation ({m}): relative residual {v['relative']:.4g}, motor-torque RMS "
                         + "/".join(f"{x:.3g}" for x in v["motor_torque_rms"]) + " N m")
        return "\n".join(lines)

    def figure(self):
        """Measured vs predicted motor torque on the validation (else the estimation) data, per joint."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        d = self.validation_data or self.data
        s = prepare(d)
        e = self.best
        pred = e.rotor_inertia * s.a2 + e.motor_damping * s.v2 + e.stiffness * (s.q2 - s.q1)
        n = self.arm.n
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.8 * n + 1), sharex=True, squeeze=False)
        t = np.arange(len(s.u)) * d.sample_time * s.settings.get("decimate", 1)
        for j, ax in enumerate(axes[:, 0]):
            ax.plot(t, s.u[:, j], label="measured u", lw=1.0)
            ax.plot(t, pred[:, j], "--", label="identified model", lw=1.0)
            ax.plot(t, s.u[:, j] - pred[:, j], label="residual", lw=0.8)
            ax.set_ylabel(f"{self.arm.joint_names[j]}\n[N m]", fontsize=8)
        axes[0, 0].legend(fontsize=7, loc="upper right")
        which = "validation trajectory" if self.validation_data else "estimation data"
        axes[0, 0].set_title(f"motor torque, {which}")
        axes[-1, 0].set_xlabel("t [s] (after trimming)")
        fig.tight_layout()
        return fig


def identify(arm: RigidArm, data: IdentificationData, *, validation: IdentificationData | None = None,
             method: str = "wls", friction=(), preprocessing: Preprocessing | None = None) -> IdentificationReport:
    """LS/WLS and the physically consistent solve on ``data``, validated on ``validation``.

    Parameters
    ----------
    arm : RigidArm
        Kinematics and prior inertial parameters (e.g. ``flexarm.load(...)`` or ``plant.arm``).
    data, validation : IdentificationData
        The estimation and (optional) validation experiments (both need link positions q1).
    method : "ls" or "wls"
    friction, preprocessing :
        As :func:`~flexarm.identify.flexible_ls`.
    """
    import time

    timings, estimates = {}, {}
    for key, fn in ((method, flexible_ls), ("physical", physical_ls)):
        t0 = time.perf_counter()
        estimates[key] = fn(data, arm, method=method, friction=friction, preprocessing=preprocessing)
        timings[key] = time.perf_counter() - t0
    val = {m: residuals(e, validation, arm, preprocessing) for m, e in estimates.items()} if validation else {}
    truth = data.meta.get("truth")
    errors = {m: relative_errors(e, truth) for m, e in estimates.items()} if truth else {}
    return IdentificationReport(estimates, val, errors, data, validation, arm, timings)


def simulated_chain(plant, *, sample_time: float = 1e-3, periods: float = 2.0, harmonics: int | None = None,
                    iterations: int = 5, exact: bool = False, seed: int = 0,
                    method: str = "wls") -> IdentificationReport:
    """Design -> experiment -> estimate -> validate on a simulated flexible plant.

    The excitation is :func:`~flexarm.identify.design_excitation` of the plant's arm (``harmonics`` default 5
    up to 3 joints, else 3; ``iterations`` of the optimiser), run for ``periods`` under the default PD + gravity
    law with realistic sensing (:func:`~flexarm.identify.realistic_sensors`, or ideal sensing and exact
    accelerations with ``exact=True``); the validation experiment is a random Fourier series of the same
    bandwidth (another seed) for one period.
    """
    from flexarm.identify.excitation import design_excitation, random_excitation
    from flexarm.identify.experiment import run_experiment
    from flexarm.sim import Sensors

    H = harmonics or (5 if plant.n <= 3 else 3)
    design = design_excitation(plant.arm, plant=plant, harmonics=H, periods=periods, iterations=iterations,
                               starts=2, criterion_samples=30 if plant.n > 3 else 60, seed=seed)
    sensors = Sensors() if exact else None
    data = run_experiment(plant, design.reference, sample_time=sample_time, sensors=sensors, seed=seed)
    data.meta["excitation_condition"] = design.condition
    val_ref = random_excitation(plant.arm, plant=plant, harmonics=H, seed=seed + 1000)
    validation = run_experiment(plant, val_ref, sample_time=sample_time, sensors=sensors, seed=seed + 1)
    return identify(plant.arm, data, validation=validation, method=method)


@dataclass(frozen=True, eq=False)
class FrequencyReport:
    """The motor-side-only frequency route (:mod:`flexarm.identify.frequency`): estimate, responses and (for
    simulated data) relative errors.

    Attributes
    ----------
    estimate : Estimate
        :func:`~flexarm.identify.frequency_fit`'s (method ``"frequency"``).
    responses : list of FrequencyResponse
        One per configuration.
    data : list of IdentificationData
    arm : RigidArm
        The prior link model of the fit.
    relative_error : dict
        {group: list} against ``meta["truth"]`` (``stiffness``, ``rotor_inertia``, ``motor_damping``,
        ``link_damping``, and ``link_inertia_seen``: per configuration and joint against M_jj(q0) of the truth's
        arm when the data carry it), else empty.
    timings : dict
        Seconds of the fit.
    """

    estimate: Estimate
    responses: list
    data: list
    arm: RigidArm
    relative_error: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready: ``route`` ``"frequency"``, ``estimates`` ({"frequency": values and std per group}),
        ``link_inertia_seen``, ``configurations``, ``relative_error`` (keys ``stiffness``, ``rotor_inertia``, ...
        when the truth is known), ``settings``, ``timings``."""
        e = self.estimate
        out = {"robot": self.arm.name, "joints": list(self.arm.joint_names), "route": "frequency",
               "samples": int(sum(d.N for d in self.data)), "sample_time": self.data[0].sample_time,
               "source": [d.meta.get("source") for d in self.data], "estimates": {"frequency": e.as_dict()},
               "configurations": e.settings["configurations"], "link_inertia_seen": e.settings["link_inertia_seen"],
               "status": {"frequency": e.settings.get("status", "ok")},
               "settings": {k: v for k, v in e.settings.items() if k not in ("link_inertia",)},
               "timings": self.timings}
        if self.relative_error:
            out["relative_error"] = self.relative_error
        return out

    def text(self) -> str:
        """A plain-text table of the estimates (and the truth of simulated data)."""
        e = self.estimate
        truth = self.data[0].meta.get("truth") if self.relative_error else None
        lines = [f"frequency route, {self.arm.name}: {len(self.data)} configuration(s), "
                 f"{e.settings['lines']} lines, {e.settings['periods']} periods averaged, weighted residual RMS "
                 f"{e.settings['residual_rms']:.3g}",
                 f"{'parameter':14s} {'estimate':>13s} {'std':>11s}" + (f" {'truth':>13s}" if truth else "")]
        for i, name in enumerate(e.names):
            row = f"{name:14s} {e.values[i]:13.6g} {e.std[i]:11.3g}"
            if truth:
                j = int(name.lstrip("KsJmD")) - 1
                row += f" {truth[e.groups[i]][j]:13.6g}"
            lines.append(row)
        for q, m in zip(e.settings["configurations"], e.settings["link_inertia_seen"], strict=True):
            lines.append(f"q0 = {np.round(q, 3).tolist()}: link inertia seen M_jj = "
                         + ", ".join(f"{x:.4g}" for x in m) + " kg m2")
        return "\n".join(lines)

    def figure(self):
        """Measured and fitted motor receptance q2_j/u_j ω² per joint at joint j's own lines and each pose: the
        measured ratio (the other joints under their PD) against the model's (G_d U)_j / U_j at the measured U."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        from flexarm.identify.frequency import receptance

        e, n = self.estimate, self.arm.n
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.8 * n + 1), sharex=True, squeeze=False)
        for c, fr in enumerate(self.responses):
            M = np.asarray(e.settings["link_inertia"][c])
            G = receptance(M, self.arm.gravity_derivative(fr.configuration), e.stiffness, e.rotor_inertia,
                           e.motor_damping, e.link_damping, fr.frequency, fr.sample_time)
            pred = np.einsum("lij,lj->li", G, fr.U)
            for j, ax in enumerate(axes[:, 0]):
                m = fr.joint == j
                w2 = (2 * np.pi * fr.frequency[m]) ** 2
                line, = ax.semilogy(fr.frequency[m], np.abs(fr.Q2[m, j] / fr.U[m, j]) * w2, ".", ms=3,
                                    label=f"measured, pose {c + 1}")
                ax.semilogy(fr.frequency[m], np.abs(pred[m, j] / fr.U[m, j]) * w2, "-", lw=0.8,
                            color=line.get_color(), label=f"fitted model, pose {c + 1}")
                ax.set_ylabel(f"{self.arm.joint_names[j]}\n|q2/u| ω² [1/(kg m2)]", fontsize=7)
        axes[0, 0].legend(fontsize=6, loc="upper left")
        axes[0, 0].set_title("motor receptance at each joint's lines (the other joints under PD)")
        axes[-1, 0].set_xlabel("f [Hz]")
        fig.tight_layout()
        return fig


def frequency_identify(arm: RigidArm, data, *, inertia: str = "fit",
                       truth_arm: RigidArm | None = None) -> FrequencyReport:
    """:func:`~flexarm.identify.frequency_fit` on ``data`` with its report.

    Parameters
    ----------
    arm : RigidArm
        The prior link model (M(q0) start or known, K_g(q0)).
    data : sequence of IdentificationData
        The frequency experiments (:func:`~flexarm.identify.run_frequency_experiment`).
    inertia : "fit" or "given"
        As :func:`~flexarm.identify.frequency_fit`.
    truth_arm : RigidArm, optional
        The true link model of simulated data: adds ``link_inertia_seen`` to the relative errors.

    Returns
    -------
    FrequencyReport
    """
    import time

    from flexarm.identify.frequency import frequency_fit, frequency_response

    data = list(data)
    responses = [frequency_response(d) for d in data]
    t0 = time.perf_counter()
    est = frequency_fit(data, arm, inertia=inertia, responses=responses)
    timings = {"frequency": time.perf_counter() - t0}
    truth = data[0].meta.get("truth")
    errors = relative_errors(est, truth) if truth else {}
    if truth and truth_arm is not None:
        errors["link_inertia_seen"] = [
            (np.abs(np.asarray(m) - np.diag(truth_arm.M(fr.configuration))) / np.diag(truth_arm.M(fr.configuration))
             ).tolist() for m, fr in zip(est.settings["link_inertia_seen"], responses, strict=True)]
    return FrequencyReport(est, responses, data, arm, errors, timings)


def simulated_frequency_chain(plant, *, configurations=None, count: int = 2, sample_time: float = 1e-3,
                              periods: int | None = None, inertia: str = "fit", prior: RigidArm | None = None,
                              exact: bool = False, seed: int = 0) -> FrequencyReport:
    """Experiment -> frequency responses -> fit on a simulated plant, motor-side data only.

    Parameters
    ----------
    plant : FlexibleJointArm
        The truth.
    configurations : (c, n), optional
        Poses [rad]; default :func:`~flexarm.identify.frequency.default_configurations` (``count`` of them).
    count : int
        Number of default poses.
    sample_time : float
        T [s].
    periods : int, optional
        Multisine periods (the first discarded); default :data:`flexarm.identify.frequency.PERIODS`.
    inertia : "fit" or "given"
        As :func:`~flexarm.identify.frequency_fit`.
    prior : RigidArm, optional
        The prior link model of the fit; default the plant's own arm (its URDF).
    exact : bool
        Ideal sensors and no torque noise.
    seed : int

    Returns
    -------
    FrequencyReport
    """
    from flexarm.identify.frequency import PERIODS, default_configurations, run_frequency_experiment
    from flexarm.sim import Sensors

    Q = default_configurations(plant.arm, count, seed=seed) if configurations is None else configurations
    kw = {"sensors": Sensors(), "torque_noise": 0.0} if exact else {}
    data = run_frequency_experiment(plant, Q, periods=PERIODS if periods is None else periods,
                                    sample_time=sample_time, seed=seed, **kw)
    return frequency_identify(prior or plant.arm, data, inertia=inertia, truth_arm=plant.arm)
