"""Named robots: the bundled thesis arms and the arms of example-robot-data.

example-robot-data's PyPI wheel ships only data (URDFs and meshes) under
``cmeel.prefix/share/example-robot-data/robots/<name>_description/``; the folder is found through the
distribution's file list (``importlib.metadata``), never a hard-coded site-packages path, and the mesh
``package://example-robot-data/...`` URIs resolve against ``cmeel.prefix/share``.
"""

from __future__ import annotations

import difflib
import functools
import importlib.metadata
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from flexarm.errors import UnknownRobotError


@dataclass(frozen=True)
class RobotEntry:
    """How to load one named robot."""

    name: str
    relpath: str  # bundled: file name in flexarm/urdf/robots; erd: path below .../robots/
    bundled: bool = False
    locked_joints: tuple[str, ...] = ()
    ee_frame: str | None = None
    note: str = ""
    aliases: tuple[str, ...] = field(default=())


_ENTRIES = (
    RobotEntry("one_link", "one_link.urdf", bundled=True, ee_frame="tip",
               note="thesis Table 2.1 one-link arm (J_a = 0.618 kg m^2, bar of 0.5 m)"),
    RobotEntry("scara2", "scara2.urdf", bundled=True, ee_frame="tip",
               note="thesis Table 2.2 two-link SCARA (point masses, G = 0)"),
    RobotEntry("panda", "panda_description/urdf/panda.urdf",
               locked_joints=("panda_finger_joint1", "panda_finger_joint2"), ee_frame="panda_hand_tcp",
               note="Franka Emika Panda, fingers locked"),
    RobotEntry("ur3", "ur_description/urdf/ur3_robot.urdf", ee_frame="tool0",
               note="UR3 (ur3_robot.urdf: the wheel's ur3.urdf does not parse)"),
    RobotEntry("ur5", "ur_description/urdf/ur5_robot.urdf", ee_frame="tool0", note="UR5"),
    RobotEntry("ur10", "ur_description/urdf/ur10_robot.urdf", ee_frame="tool0", note="UR10"),
    RobotEntry("z1", "z1_description/urdf/z1.urdf", locked_joints=("jointGripper",),
               ee_frame="gripperStator", note="Unitree Z1, gripper locked"),
    RobotEntry("xarm7", "xarm_description/urdf/xarm7.urdf", ee_frame="link_eef", note="UFactory xArm7"),
    RobotEntry("so100", "so_arm_description/urdf/so100.urdf", locked_joints=("gripper",),
               ee_frame="gripper", note="SO-100 arm, gripper locked"),
    RobotEntry("so101", "so_arm_description/urdf/so101.urdf", locked_joints=("gripper",),
               ee_frame="gripper_frame_link", note="SO-101 arm, gripper locked"),
    RobotEntry("kinova", "kinova_description/robots/kinova.urdf", ee_frame="j2s6s200_end_effector",
               note="Kinova Jaco j2s6s200 (continuous joints 1, 4, 6)"),
    RobotEntry("double_pendulum", "double_pendulum_description/urdf/double_pendulum.urdf",
               ee_frame="link2", note="double pendulum, gravity acts"),
    RobotEntry("double_pendulum_continuous",
               "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
               ee_frame="link2", note="double pendulum with continuous joints"),
)
ROBOTS: dict[str, RobotEntry] = {e.name: e for e in _ENTRIES}


@functools.cache
def erd_share_dir() -> Path | None:
    """``.../cmeel.prefix/share`` of the installed example-robot-data wheel, or None."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    for f in dist.files or ():
        parts = Path(str(f)).parts
        if "example-robot-data" in parts and "share" in parts:
            i = parts.index("share")
            if parts[i + 1] == "example-robot-data":
                return Path(str(dist.locate_file(Path(*parts[: i + 1]))))
    return None


def bundled_path(filename: str) -> Path:
    return Path(str(resources.files("flexarm.urdf") / "robots" / filename))


def entry_path(entry: RobotEntry) -> Path:
    if entry.bundled:
        return bundled_path(entry.relpath)
    share = erd_share_dir()
    if share is None:
        raise UnknownRobotError(
            f"robot {entry.name!r} comes from example-robot-data, which is not installed "
            "(pip install example-robot-data)"
        )
    return share / "example-robot-data" / "robots" / entry.relpath


def lookup(name: str) -> RobotEntry:
    """The catalogue entry of a robot name, or :class:`UnknownRobotError` listing close matches."""
    try:
        return ROBOTS[name]
    except KeyError:
        close = difflib.get_close_matches(name, list(ROBOTS), n=4, cutoff=0.4)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        raise UnknownRobotError(
            f"unknown robot {name!r}{hint} Known robots: {', '.join(ROBOTS)}. "
            "Any other URDF loads by file path or XML string."
        ) from None
