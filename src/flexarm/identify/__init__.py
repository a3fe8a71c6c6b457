"""Identification of the flexible-joint model of an arm from its own experiment data (issue #19).

Design -> experiment -> estimate -> validate:

=================================  ====================================================================
:mod:`.data`                       :class:`IdentificationData` (t, q2, u, optional q1, v1, v2, τ_J, a1, a2),
                                   CSV / Parquet :func:`load`, ROS 2 bags :func:`load_bag`,
                                   :meth:`IdentificationData.save`
:mod:`.excitation`                 :class:`FourierExcitation` (a flexarm reference), :func:`design_excitation`
                                   (Swevers et al. 1997: κ or the D-criterion of the stacked base regressor
                                   within the limits and a self-collision margin)
:mod:`.experiment`                 :func:`run_experiment`: the excitation on a flexible plant under a stock
                                   law with realistic sensing -> IdentificationData
:mod:`.frequency`                  the motor-side-only route: :func:`design_multisine`,
                                   :func:`run_frequency_experiment` (multisine torques at held poses),
                                   :func:`frequency_response` (indirect closed-loop spectra),
                                   :func:`frequency_fit` (Ks, Jm, Dm, D, M(q0) of the linearised model)
:mod:`.writeback`                  :func:`write_urdf`: the identified inertials into the source URDF
:mod:`.estimators`                 :func:`flexible_ls` (IDIM-LS/WLS of Ks, π_b, D, Jm, Dm, Coulomb),
                                   :func:`physical_ls` (pseudo-inertias ⪰ 0, cvxpy), :func:`link_ls`,
                                   :func:`drive_ls`, :func:`residuals`, :func:`relative_errors`
=================================  ====================================================================

All of it sits above :mod:`flexarm.sim` and below the scenarios and the CLI.
"""

from flexarm.identify.data import IdentificationData, from_columns, load, load_bag
from flexarm.identify.estimators import (
    Estimate,
    Preprocessing,
    drive_ls,
    flexible_ls,
    is_physical,
    link_ls,
    physical_ls,
    prepare,
    pseudo_inertia,
    relative_errors,
    residuals,
)
from flexarm.identify.excitation import (
    ExcitationDesign,
    FourierExcitation,
    check_limits,
    condition_number,
    design_excitation,
    log_det,
    min_self_distance,
    random_excitation,
)
from flexarm.identify.experiment import realistic_sensors, run_experiment, truth
from flexarm.identify.frequency import (
    FrequencyResponse,
    Multisine,
    design_multisine,
    frequency_fit,
    frequency_response,
    load_experiment,
    receptance,
    run_frequency_experiment,
    save_experiment,
)
from flexarm.identify.writeback import write_urdf

__all__ = [
    "Estimate",
    "ExcitationDesign",
    "FourierExcitation",
    "FrequencyResponse",
    "IdentificationData",
    "Multisine",
    "Preprocessing",
    "check_limits",
    "condition_number",
    "design_excitation",
    "design_multisine",
    "drive_ls",
    "flexible_ls",
    "frequency_fit",
    "frequency_response",
    "from_columns",
    "is_physical",
    "link_ls",
    "load",
    "load_bag",
    "load_experiment",
    "log_det",
    "min_self_distance",
    "physical_ls",
    "prepare",
    "pseudo_inertia",
    "random_excitation",
    "realistic_sensors",
    "receptance",
    "relative_errors",
    "residuals",
    "run_experiment",
    "run_frequency_experiment",
    "save_experiment",
    "truth",
    "write_urdf",
]
