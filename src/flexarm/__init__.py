"""flexarm: motion control of robot arms with flexible joints.

Load any URDF arm into Pinocchio (:func:`load` -> :class:`RigidArm`), add Spong's flexible-joint
layer, run the thesis's controllers and observers against it, and look at the results.
"""

from flexarm import errors, flexjoint
from flexarm.dynamics import BaseParameters, RigidArm
from flexarm.errors import ConfigError, DivergenceError, FlexarmError, UnknownRobotError, URDFError
from flexarm.flexjoint import FlexibleJointArm
from flexarm.urdf import load, robots

__version__ = "0.1.0"

__all__ = [
    "BaseParameters",
    "ConfigError",
    "DivergenceError",
    "FlexarmError",
    "FlexibleJointArm",
    "RigidArm",
    "URDFError",
    "UnknownRobotError",
    "__version__",
    "errors",
    "flexjoint",
    "load",
    "robots",
]
