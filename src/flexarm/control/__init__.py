"""Control laws. One module per family; shared pieces in :mod:`._common`.

=========================  ===========================================================  ========
law                        what                                                         measures
=========================  ===========================================================  ========
``MotorPD``                local motor PD of thesis 5.7 item 1                          q2, v2
``PDGravity``              motor PD + gravity compensation (Tomei 1991)                 q2, v2
``RigidComputedTorque``    computed torque that ignores flexibility (rigid limit 2.2.7) q2, v2 | q1, v1
=========================  ===========================================================  ========
"""

from flexarm.control._common import Law, gain
from flexarm.control.pd import MotorPD, PDGravity, RigidComputedTorque

#: name -> (class, one-line description); the CLI's `flexarm controllers` prints this.
CATALOG = {
    "pd": (MotorPD, "local motor PD of thesis 5.7 (u = G Kp (q1d - q2) + G Kv (dq1d - dq2)); motor only"),
    "pd_gravity": (PDGravity, "motor PD with gravity compensation at q1d (Tomei 1991); motor only"),
    "computed_torque": (RigidComputedTorque, "rigid computed torque ignoring joint flexibility (2.2.7)"),
}

__all__ = ["CATALOG", "Law", "MotorPD", "PDGravity", "RigidComputedTorque", "gain"]
