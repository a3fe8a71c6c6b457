"""Control laws. One module per family; shared pieces in the private ``flexarm.control._common``.

=========================  ===========================================================  ========
law                        what                                                         measures
=========================  ===========================================================  ========
``MotorPD``                local motor PD of thesis 5.7 item 1                          q2, v2
``PDGravity``              motor PD + gravity compensation (Tomei 1991)                 q2, v2
``RigidComputedTorque``    computed torque ignoring flexibility (rigid limit 2.2.7)     q2, v2 | q1, v1
``AdaptiveController``     ch3 adaptive (3.3.1)-(3.3.3), q2d from (3.3.9)               q1, v1, q2, v2
``RobustController``       ch4 robust (4.3.3)-(4.3.4), q2d from (4.3.13)                q1, v1, q2, v2
``RigidH2`` ``RigidHinf``  ch6 H2 / nonlinear H∞ for a rigid arm (6.2.x, 6.3.x)         q1, v1
``FlexibleHinf``           ch6 H∞ with q2d of (6.4.3): (6.4.6) link or (6.4.13) motor   q1, v1, q2, v2 | q2, v2
``FullStateTracking``      ch5 nonadaptive tracking, θd (5.3.1) + (5.3.5)               q1, v1, q2, v2
``ObserverTracking``       ch5 tracking + sliding observer (5.4.8) + (5.4.14)           q2, v2, a2
``AdaptiveObserverTr...``  ch5 adaptive + robust sliding observer (5.5.9)-(5.5.10)      q2, v2, a2
=========================  ===========================================================  ========
"""

from flexarm.control import registry
from flexarm.control._common import Law, gain
from flexarm.control.adaptive import AdaptiveController
from flexarm.control.hinf import FlexibleHinf, RigidH2, RigidHinf
from flexarm.control.pd import MotorPD, PDGravity, RigidComputedTorque
from flexarm.control.robust import RobustController, implicit_motor_offset, relative_bounds
from flexarm.control.tracking import AdaptiveObserverTracking, FullStateTracking, ObserverTracking

#: name -> (class, one-line description), a live view of :mod:`flexarm.control.registry` (the registry
#: holds the full entries: family, measures, flexible_aware, default model); `flexarm controllers` prints it.
CATALOG = registry.CatalogView()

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
    "registry",
    "relative_bounds",
]
