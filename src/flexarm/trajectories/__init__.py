"""Reference trajectories q1d(t) with exact derivatives up to the 4th order (assumptions A3.2, A5.2).

All references implement :class:`flexarm.signals.Reference` (``ref.n``, ``ref.duration``, ``ref(t)`` ->
:class:`~flexarm.signals.ReferenceSample`) and offer ``ref.sample(ts)`` -> dict of (T, n) arrays. They
start and end at rest; before t = 0 they hold the initial values and after ``duration`` the final ones,
with zero derivatives.

=========================  =====================================================================
``rest_to_rest``           quintic / septic / nonic rest-to-rest joint move
``JointMove``              rest-to-rest joint moves through waypoints, with dwells
``SpeedPattern``           the accelerate-cruise-decelerate pattern of section 3.5, repeated
``cartesian_square``       the Cartesian square of section 5.7 on the planar 2R SCARA (exact IK)
``Planar2RReference``      any Cartesian path of the planar 2R arm through its closed-form IK
``CartesianMove``          straight Cartesian lines for any arm, differential IK + spline
``cartesian_line``         one such line
=========================  =====================================================================
"""

from .base import DERIVATIVE_KEYS, TrajectoryReference
from .cartesian import ArmKinematics, CartesianMove, cartesian_line
from .jet import Jet
from .planar import SQUARE_CORNERS, Planar2RReference, cartesian_square, planar_2r_fk, planar_2r_ik
from .polynomial import REST_TO_REST_ORDERS, JointMove, PolynomialReference, rest_to_rest, smoothstep
from .speed_pattern import SpeedPattern

__all__ = [
    "DERIVATIVE_KEYS",
    "REST_TO_REST_ORDERS",
    "SQUARE_CORNERS",
    "ArmKinematics",
    "CartesianMove",
    "Jet",
    "JointMove",
    "Planar2RReference",
    "PolynomialReference",
    "SpeedPattern",
    "TrajectoryReference",
    "cartesian_line",
    "cartesian_square",
    "planar_2r_fk",
    "planar_2r_ik",
    "rest_to_rest",
    "smoothstep",
]
