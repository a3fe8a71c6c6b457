"""Control laws. One module per family; shared pieces in :mod:`._common`.

=========================  ===========================================================  ========
law                        what                                                         measures
=========================  ===========================================================  ========
``MotorPD``                local motor PD of thesis 5.7 item 1                          q2, v2
``PDGravity``              motor PD + gravity compensation (Tomei 1991)                 q2, v2
``RigidComputedTorque``    computed torque that ignores flexibility (rigid limit 2.2.7) q2, v2 | q1, v1
``FullStateTracking``      ch5 nonadaptive tracking, θd (5.3.1) + (5.3.5)               q1, v1, q2, v2
``ObserverTracking``       ch5 tracking + sliding observer (5.4.8) + (5.4.14)           q2, v2, a2
``AdaptiveObserverTr...``  ch5 adaptive + robust sliding observer (5.5.9)-(5.5.10)      q2, v2, a2
=========================  ===========================================================  ========
"""

from flexarm.control._common import Law, gain
from flexarm.control.pd import MotorPD, PDGravity, RigidComputedTorque
from flexarm.control.tracking import AdaptiveObserverTracking, FullStateTracking, ObserverTracking, tracking_conditions

#: name -> (class, one-line description); the CLI's `flexarm controllers` prints this.
CATALOG = {
    "pd": (MotorPD, "local motor PD of thesis 5.7 (u = G Kp (q1d - q2) + G Kv (dq1d - dq2)); motor only"),
    "pd_gravity": (PDGravity, "motor PD with gravity compensation at q1d (Tomei 1991); motor only"),
    "computed_torque": (RigidComputedTorque, "rigid computed torque ignoring joint flexibility (2.2.7)"),
    "tracking_full_state": (FullStateTracking, "ch5 full-state nonadaptive tracking (5.3.1)+(5.3.5); q1, v1, q2, v2"),
    "tracking_observer": (ObserverTracking, "ch5 tracking with sliding observer (5.4.8)+(5.4.14); motor only"),
    "tracking_adaptive": (AdaptiveObserverTracking,
                          "ch5 adaptive tracking with robust sliding observer (5.5.9)+(5.5.10); motor only"),
}

__all__ = ["CATALOG", "AdaptiveObserverTracking", "FullStateTracking", "Law", "MotorPD", "ObserverTracking",
           "PDGravity", "RigidComputedTorque", "gain", "tracking_conditions"]
