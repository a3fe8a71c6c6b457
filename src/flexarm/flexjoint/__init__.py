"""The flexible-joint layer: Spong's reduced model (thesis ch. 2) on any :class:`~flexarm.RigidArm`.

* :class:`FlexibleJointArm` — dynamics (2.2.5)-(2.2.6), the mixed form (3.2.1), the θ form
  (5.2.4)-(5.2.5), linear-in-parameters forms (4.2.1), energy (P3);
* ``flexarm.flexjoint.modes`` — linearisation, joint-mode frequencies (:func:`modes`),
  :func:`stiffness_for_frequency`;
* :mod:`.drives` — :func:`with_drives`: catalogue-sized drives for any URDF arm, :func:`drive_table`;
* :mod:`.rigid_plant` — :class:`RigidPlant`, the Ks -> ∞ limit (2.2.7) for :func:`flexarm.simulate`;
* :mod:`.thesis` — Tables 2.1, 2.2, 6.1;
* :mod:`.uncertainty` — mismatched models (:func:`perturbed`, :class:`Bounds`) and physically consistent
  parameter boxes for the adaptive laws (:func:`physical_box`);
* :mod:`.disturbances` — T_d of 3.4.1 (Coulomb friction, torques), payload changes.
"""

from flexarm.flexjoint import thesis
from flexarm.flexjoint.disturbances import CoulombFriction, TorqueDisturbance
from flexarm.flexjoint.drives import Drive, DriveTable, drive_table, with_drives
from flexarm.flexjoint.model import FlexibleJointArm, MixedForm, Payload
from flexarm.flexjoint.modes import Modes, modes, stiffness_for_frequency
from flexarm.flexjoint.parameterization import Parameterization, motor_regressor, stiffness_regressor
from flexarm.flexjoint.rigid_plant import RigidPlant
from flexarm.flexjoint.uncertainty import Bounds, PhysicalBox, perturbed, physical_box

__all__ = [
    "Bounds",
    "CoulombFriction",
    "Drive",
    "DriveTable",
    "FlexibleJointArm",
    "MixedForm",
    "Modes",
    "Parameterization",
    "Payload",
    "PhysicalBox",
    "RigidPlant",
    "TorqueDisturbance",
    "drive_table",
    "modes",
    "motor_regressor",
    "perturbed",
    "physical_box",
    "stiffness_for_frequency",
    "stiffness_regressor",
    "thesis",
    "with_drives",
]
