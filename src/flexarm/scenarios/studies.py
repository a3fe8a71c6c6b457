"""Case functions for sweeps (:func:`flexarm.sweep.sweep`): one sample dict -> one Scenario.

They live in the package so that Dask workers can import them.

The Monte Carlo study of the SCARA square (issue: robustness over mismatched models) draws, per sample,
a model within ±``spread`` of Table 2.2 and builds each law from it, following each chapter's
assumptions about what is known:

==================  ==========================================================  ========================
law                 what                                                        mismatched in the model
==================  ==========================================================  ========================
``pd``              motor PD of 5.7 (only the gear ratios are used)             (nothing it uses)
``computed_torque`` rigid computed torque on motor encoders (2.2.7)             every parameter
``robust``          ch4 robust law, ρ = 50 % per parameter, γ1 = 10             every parameter
``tracking``        ch5 sliding-observer tracking (working gains, 2 ms)         link parameters (A5.3)
``adaptive``        ch5 adaptive tracking (working configuration)               link parameters (A5.3)
==================  ==========================================================  ========================
"""

from __future__ import annotations

import numpy as np

from flexarm.control import MotorPD, RigidComputedTorque, RobustController
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis
from flexarm.scenarios import Scenario
from flexarm.trajectories import cartesian_square

LAWS = ("pd", "computed_torque", "robust", "tracking", "adaptive")
T = 0.002


def _model(plant, spread: float, seed: int, link_only: bool, bounds: str | None = None):
    if bounds == "table_6_1":  # drawn uniformly inside Table 6.1's nominal ± Δ
        box = thesis.scara2_bounds()
        if link_only:
            box = type(box)({k: box.nominal[k] for k in ("mass", "link_damping")},
                            {k: box.delta[k] for k in ("mass", "link_damping")})
        return box.sample(plant, np.random.default_rng(seed))
    if bounds is not None:
        raise ConfigError(f"box must be None or 'table_6_1', got {bounds!r}")
    if spread <= 0:
        return plant
    only = ("link_inertia", "link_damping") if link_only else None
    return plant.perturbed(spread, seed=seed, only=only)


def _law(law: str, plant, model, ref, scale: float):
    if law == "pd":
        return MotorPD(model, kp=100.0, kv=2.0 * scale)
    if law == "computed_torque":
        return RigidComputedTorque(model, kp=900.0, kv=60.0 * scale, feedback="motor")
    if law == "robust":
        return RobustController(model, sample_time=T, lam=10.0, kd1=40.0 * scale, kd2=40.0 * scale,
                                relative_bounds={"stiffness": 0.5, "link": 0.5, "motor": 0.5}, gamma1=10.0)
    from flexarm.scenarios import ch5

    P = model.parameterization(drop_zero=True).values[2:7]  # the model's [ZZ1R, MX2, ZZ2, D1, D2]
    if law == "tracking":
        return ch5.working_law(plant, P=P)
    lower, upper = ch5._box(plant)  # A5.5: ±50 % of the truth, known a priori
    P0 = np.clip(P, lower, upper)
    qs = ref.sample(np.linspace(0.0, ref.duration, 41))["q"]
    worst = qs[[np.argmin(qs[:, 1]), np.argmax(qs[:, 1])]]
    opts = {**ch5.ADAPTIVE, "rho": (0.0, 0.0, 0.0, 0.0), "observer_gains": ch5.ADAPTIVE_OBSERVER,
            "min_inertia": 0.5 * ch5.LinkModel(plant, P0).check_positive(qs), "consistency_configurations": worst}
    return ch5.adaptive_law(plant, P0, lower, upper, configurations=qs, **opts)


def square_mismatch(sample: dict) -> Scenario:
    """The SCARA square (Table 2.2 truth) with a law built from a model drawn within ±``spread``.

    Keys: ``law`` in :data:`LAWS` (default "pd"), ``spread`` (relative, e.g. 0.5), ``seed`` (int); optional
    ``box="table_6_1"`` (draw inside Table 6.1's nominal ± Δ instead of ±spread around Table 2.2),
    ``laps`` (default 1), ``duration`` [s] and ``gain_scale`` (multiplies the law's velocity gain, to
    provoke sampled-data instability).
    """
    law = sample.get("law", "pd")
    if law not in LAWS:
        raise ConfigError(f"law must be one of {LAWS}, got {law!r}")
    plant = thesis.scara2()
    ref = cartesian_square(profile="literal", laps=int(sample.get("laps", 1)))
    model = _model(plant, float(sample.get("spread", 0.0)), int(sample.get("seed", 0)),
                   link_only=law in ("tracking", "adaptive"), bounds=sample.get("box"))
    ctl = _law(law, plant, model, ref, float(sample.get("gain_scale", 1.0)))
    settings = {"sample_time": T}
    if "duration" in sample:
        settings["duration"] = float(sample["duration"])
    return Scenario(f"square_mismatch[{law}]", plant, ctl, ref, settings)
