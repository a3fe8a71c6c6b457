"""The thesis's parameter sets as data: Table 2.1 (one link), Table 2.2 (SCARA truth), Table 6.1
(SCARA nominal model and uncertainty bounds).

>>> from flexarm.flexjoint import thesis
>>> plant = thesis.scara2()                 # Table 2.2
>>> model = thesis.scara2_nominal()         # Table 6.1 nominal values
>>> bounds = thesis.scara2_bounds()         # Table 6.1 Δ's, per parameter
"""

from __future__ import annotations

import numpy as np

from flexarm.flexjoint.model import FlexibleJointArm
from flexarm.flexjoint.uncertainty import Bounds
from flexarm.urdf import load

#: Table 2.1 (one-link arm).
TABLE_2_1 = {"Ks": 8208.7, "Ja": 0.618, "Da": 0.22, "Jm": 0.45, "Dm": 5.62, "Gr": 53.5}
#: Table 2.2 (two-link SCARA), per joint.
TABLE_2_2 = {
    "m": (14.9, 12.04), "l": (0.435, 0.265), "lc": (0.0738, 0.2115), "D": (3.154, 3.154),
    "Jm": (1.8, 0.45), "Dm": (3.91, 0.96), "Gr": (100.135, 50.1775), "Ks": (9.1e4, 1.73e4),
}
#: Table 6.1 (nominal values and uncertainty bounds for chapter 6), per joint.
TABLE_6_1 = {
    "m0": (10.0, 8.0), "D0": (2.0, 2.0), "Jm0": (1.2, 0.3), "Dm0": (2.6, 0.64), "Ks0": (1.2e5, 2.3e4),
    "dm": (4.9, 4.04), "dD": (1.154, 1.154), "dJm": (0.6, 0.15), "dDm": (1.31, 0.32), "dKs": (3.1e4, 0.5e4),
}


def one_link() -> FlexibleJointArm:
    """The one-link arm of Table 2.1 (link inertia and damping come from the bundled URDF)."""
    t = TABLE_2_1
    return FlexibleJointArm(load("one_link"), stiffness=t["Ks"], rotor_inertia=t["Jm"], link_damping=t["Da"],
                            motor_damping=t["Dm"], gear_ratio=t["Gr"], name="one_link (Table 2.1)")


def scara2() -> FlexibleJointArm:
    """The two-link SCARA of Table 2.2 (the truth of chapters 5 and 6)."""
    t = TABLE_2_2
    return FlexibleJointArm(load("scara2"), stiffness=t["Ks"], rotor_inertia=t["Jm"], link_damping=t["D"],
                            motor_damping=t["Dm"], gear_ratio=t["Gr"], name="scara2 (Table 2.2)")


def scara2_nominal() -> FlexibleJointArm:
    """The nominal model of Table 6.1: masses 10.0 / 8.0 kg on the Table 2.2 geometry (lengths and
    centres of mass are not uncertain in the thesis), D0, Jm0, Dm0, Ks0.

    Built from the physical values, not from the printed M0 of section 6.5 (which repeats the
    lc1² slip of (2.4.15)).
    """
    truth, t = scara2(), TABLE_6_1
    scale = np.repeat(np.asarray(t["m0"]) / np.asarray(TABLE_2_2["m"]), 10)  # point masses: π ∝ m
    arm = truth.arm.with_dynamic_parameters(truth.arm.pi * scale, name="scara2 nominal (Table 6.1)")
    return FlexibleJointArm(arm, stiffness=t["Ks0"], rotor_inertia=t["Jm0"], link_damping=t["D0"],
                            motor_damping=t["Dm0"], gear_ratio=TABLE_2_2["Gr"], name="scara2 nominal (Table 6.1)")


def scara2_bounds() -> Bounds:
    """Table 6.1's uncertainty: nominal ± Δ for masses, D, Jm, Dm, Ks.

    Note (THESIS_NOTES): the joint-2 stiffness interval 2.3e4 ± 0.5e4 does not contain the Table 2.2
    value 1.73e4; section 6.5 prints the joint-1 bound as 3.0e4 where the table has 3.1e4.
    """
    t = TABLE_6_1
    return Bounds(
        nominal={"mass": t["m0"], "link_damping": t["D0"], "rotor_inertia": t["Jm0"],
                 "motor_damping": t["Dm0"], "stiffness": t["Ks0"]},
        delta={"mass": t["dm"], "link_damping": t["dD"], "rotor_inertia": t["dJm"],
               "motor_damping": t["dDm"], "stiffness": t["dKs"]},
    )
