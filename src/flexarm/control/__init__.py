"""Control laws. One module per family; shared pieces in :mod:`._common`.

=========================  ===========================================================  ========
law                        what                                                         measures
=========================  ===========================================================  ========
``MotorPD``                local motor PD of thesis 5.7 item 1                          q2, v2
``PDGravity``              motor PD + gravity compensation (Tomei 1991)                 q2, v2
``RigidComputedTorque``    computed torque that ignores flexibility (rigid limit 2.2.7) q2, v2 | q1, v1
``AdaptiveController``     ch3 adaptive (3.3.1)-(3.3.3), q2d from (3.3.9)               q1, v1, q2, v2
``RobustController``       ch4 robust (4.3.3)-(4.3.4), q2d from (4.3.13)                q1, v1, q2, v2
``RigidH2``, ``RigidHinf``  ch6 H2 / nonlinear H∞ for a rigid arm (6.2.x, 6.3.x)         q1, v1
``FlexibleHinf``           ch6 H∞ with q2d of (6.4.3): (6.4.6) link or (6.4.13) motor   q1, v1, q2, v2 | q2, v2
``FullStateTracking``      ch5 nonadaptive tracking, θd (5.3.1) + (5.3.5)               q1, v1, q2, v2
``ObserverTracking``       ch5 tracking + sliding observer (5.4.8) + (5.4.14)           q2, v2, a2
``AdaptiveObserverTr...``  ch5 adaptive + robust sliding observer (5.5.9)-(5.5.10)      q2, v2, a2
=========================  ===========================================================  ========
"""

from flexarm.control._common import Law, gain
from flexarm.control.adaptive import AdaptiveController
from flexarm.control.hinf import FlexibleHinf, RigidH2, RigidHinf
from flexarm.control.pd import MotorPD, PDGravity, RigidComputedTorque
from flexarm.control.robust import RobustController, implicit_motor_offset, relative_bounds
from flexarm.control.tracking import AdaptiveObserverTracking, FullStateTracking, ObserverTracking, tracking_conditions

#: name -> (class, one-line description); the CLI's `flexarm controllers` prints this.
CATALOG = {
    "pd": (MotorPD, "local motor PD of thesis 5.7 (u = G Kp (q1d - q2) + G Kv (dq1d - dq2)); motor only"),
    "pd_gravity": (PDGravity, "motor PD with gravity compensation at q1d (Tomei 1991); motor only"),
    "computed_torque": (RigidComputedTorque, "rigid computed torque ignoring joint flexibility (2.2.7)"),
    "adaptive": (AdaptiveController, "ch3 adaptive law (3.3.1)-(3.3.3): link + motor feedback, known/unknown split, "
                 "digital or analytic q2d derivatives"),
    "robust": (RobustController, "ch4 robust law (4.3.3)-(4.3.4): continuous per-parameter robust terms, implicit "
               "K̂s solved exactly"),
    "h2_rigid": (RigidH2, "ch6 H2 law for a rigid arm (6.2.12)+(6.2.19); q1, v1"),
    "hinf_rigid": (RigidHinf, "ch6 nonlinear H-infinity law for a rigid arm (6.3.12)+(6.3.19); q1, v1"),
    "hinf_flexible": (FlexibleHinf, "ch6 H-infinity law for flexible joints, q2d of (6.4.3), with link information "
                      "(6.4.6) or motor only (6.4.13), robust terms (6.4.7)"),
    "tracking_full_state": (FullStateTracking, "ch5 full-state nonadaptive tracking (5.3.1)+(5.3.5); q1, v1, q2, v2"),
    "tracking_observer": (ObserverTracking, "ch5 tracking with sliding observer (5.4.8)+(5.4.14); motor only"),
    "tracking_adaptive": (AdaptiveObserverTracking,
                          "ch5 adaptive tracking with robust sliding observer (5.5.9)+(5.5.10); motor only"),
}

__all__ = [
    "CATALOG",
    "AdaptiveController",
    "AdaptiveObserverTracking",
    "FlexibleHinf",
    "FullStateTracking",
    "Law",
    "MotorPD",
    "ObserverTracking",
    "PDGravity",
    "RigidComputedTorque",
    "RigidH2",
    "RigidHinf",
    "RobustController",
    "gain",
    "implicit_motor_offset",
    "relative_bounds",
    "tracking_conditions",
]
