"""Loading arms: a file path, a URDF XML string, a bundled thesis robot or an example-robot-data name.

>>> import flexarm as fa
>>> arm = fa.load("scara2")            # bundled, thesis Table 2.2
>>> arm = fa.load("panda")             # example-robot-data, finger joints locked
>>> arm = fa.load("/path/to/my.urdf", package_dirs=["/path/to/share"])

Every URDF goes through the hardened reader and checks of :mod:`flexarm.urdf._checks` and yourdfpy's
validation before Pinocchio builds the model; the visual/collision geometry is built lazily, on first
use of ``arm.visual_model``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import pinocchio as pin
from lxml import etree

from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError, UnknownRobotError, URDFError
from flexarm.urdf import _checks
from flexarm.urdf.catalog import ROBOTS, RobotEntry, entry_path, erd_share_dir, lookup

__all__ = ["ROBOTS", "load", "robots"]


def _yourdfpy_validate(root: etree._Element, where: str) -> None:
    import yourdfpy

    logging.getLogger("yourdfpy").setLevel(logging.CRITICAL)
    try:
        robot = yourdfpy.URDF._parse_robot(xml_element=root)
        urdf = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False)
    except Exception as exc:  # yourdfpy raises plain Python errors on malformed elements
        raise URDFError(f"{where}: yourdfpy cannot read the URDF: {exc}") from None
    errors: list = []
    urdf.validate(validation_fn=lambda errs: errors.extend(errs) or not errs)
    if errors:
        raise URDFError(f"{where}: invalid URDF: " + "; ".join(str(e) for e in errors[:5]))


@contextlib.contextmanager
def _native_stderr():
    """Capture what native code (urdfdom) prints on file descriptor 2, so that it ends up in our error
    message instead of on the user's terminal. Yields a list that holds the text afterwards."""
    said: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            said.append(tmp.read().decode(errors="replace"))


def _rename_joints_clashing_with_links(root: etree._Element) -> dict[str, str]:
    """Pinocchio's buildReducedModel fails on a joint named like a link (so100's "gripper"):
    such joints get the suffix ``_joint``. Returns {old name: new name}."""
    links = {lk.get("name") for lk in root.findall("link")}
    renamed = {}
    for joint in root.findall("joint"):
        old = joint.get("name")
        if old in links:
            new = old + "_joint"
            joint.set("name", new)
            renamed[old] = new
    for mimic in root.iter("mimic"):
        if mimic.get("joint") in renamed:
            mimic.set("joint", renamed[mimic.get("joint")])
    return renamed


def _read_source(source) -> tuple[bytes, str, Path | None, RobotEntry | None]:
    """(xml bytes, description for messages, folder of the file, catalogue entry)."""
    if isinstance(source, Path):
        path = source
    elif isinstance(source, str):
        if source.lstrip().startswith("<"):
            return source.encode(), "URDF string", None, None
        if source in ROBOTS:
            entry = ROBOTS[source]
            path = entry_path(entry)
            return path.read_bytes(), f"robot {source!r} ({path.name})", path.parent, entry
        if not (os.sep in source or source.endswith((".urdf", ".xml"))):
            lookup(source)  # raises UnknownRobotError with close matches
        path = Path(source)
    else:
        raise ConfigError(f"source must be a path, a URDF string or a robot name, not {type(source).__name__}")
    if not path.is_file():
        raise URDFError(f"URDF file not found: {str(path)!r}")
    size = path.stat().st_size
    if size > _checks.MAX_URDF_BYTES:
        raise URDFError(f"{path}: {size} bytes exceeds the limit of {_checks.MAX_URDF_BYTES} bytes")
    return path.read_bytes(), str(path), path.parent, None


def load(source, *, package_dirs: Sequence[str | os.PathLike] | None = None,
         locked_joints: Sequence[str] | None = None, locked_positions: Mapping[str, float] | None = None,
         ee_frame: str | None = None, damping=None, check_meshes: bool = True,
         name: str | None = None) -> RigidArm:
    """Load an arm as a :class:`~flexarm.dynamics.RigidArm`.

    Parameters
    ----------
    source : str or pathlib.Path
        A file path, a URDF XML string, a bundled robot (``"one_link"``, ``"scara2"``) or an
        example-robot-data name (``"panda"``, ``"ur5"``, ...; see :func:`robots`).
    package_dirs : list of paths, optional
        Folders against which ``package://`` mesh URIs resolve. example-robot-data's share folder is
        always included when that wheel is installed.
    locked_joints : list of str, optional
        Joints to lock (Pinocchio ``buildReducedModel``). Default: the catalogue's choice for named
        robots (e.g. the panda's fingers), none otherwise. Pass ``()`` to lock nothing.
    locked_positions : mapping joint name -> position, optional
        Where locked joints are held (default: Pinocchio's neutral configuration).
    ee_frame : str, optional
        End-effector frame (default: catalogue choice, else the last body frame).
    damping : float or (n,) array, optional
        Link viscous damping D [N m s/rad]; default: the URDF's ``<dynamics damping>``.
    check_meshes : bool
        Refuse a URDF whose mesh files are missing (default True).
    """
    xml, where, base_dir, entry = _read_source(source)
    root = _checks.parse_xml(xml, where)
    _checks.check_tree(root, where)
    _checks.check_numbers(root, where)
    _checks.check_joints(root, where)
    _checks.check_inertials(root, where)
    dirs = [Path(d) for d in (package_dirs or ())]
    share = erd_share_dir()
    if share is not None:
        dirs.append(share)
    meshes = _checks.resolve_meshes(root, where, dirs, base_dir, check_exists=check_meshes)
    _yourdfpy_validate(root, where)
    renamed = _rename_joints_clashing_with_links(root)
    for ref in meshes:  # hand Pinocchio absolute, already-checked paths
        ref.element.set("filename", str(ref.path))
    xml_text = etree.tostring(root, encoding="unicode")
    with _native_stderr() as said:
        try:
            full = pin.buildModelFromXML(xml_text)
        except (RuntimeError, ValueError) as exc:
            full, failure = None, exc
    if full is None:
        detail = " ".join(line.strip() for line in said[0].splitlines() if line.startswith("Error:"))
        raise URDFError(f"{where}: Pinocchio/urdfdom cannot build the model: {failure}"
                        + (f" ({detail})" if detail else ""))

    if locked_joints is None:
        locked_joints = entry.locked_joints if entry else ()
    locked_joints = [renamed.get(j, j) for j in locked_joints]
    unknown = [j for j in locked_joints if not full.existJointName(j)]
    if unknown:
        raise ConfigError(f"locked_joints names unknown joints {unknown}; joints: {list(full.names[1:])}")
    q_ref = pin.neutral(full)
    for jname, value in (locked_positions or {}).items():
        jname = renamed.get(jname, jname)  # the user names the joint as the URDF does
        if jname not in locked_joints:
            raise ConfigError(f"locked_positions names {jname!r}, which is not in locked_joints {list(locked_joints)}")
        jid = full.getJointId(jname)
        q_ref[full.idx_qs[jid]] = float(value)
    ids = [full.getJointId(j) for j in locked_joints]
    model = pin.buildReducedModel(full, ids, q_ref) if ids else full

    def geometry():
        geoms = [pin.buildGeomFromUrdfString(full, xml_text, kind, package_dirs=[str(d) for d in dirs])
                 for kind in (pin.VISUAL, pin.COLLISION)]
        if ids:
            _, geoms = pin.buildReducedModel(full, geoms, ids, q_ref)
        return tuple(geoms)

    if ee_frame is None and entry is not None:
        ee_frame = entry.ee_frame
    arm_name = name or (entry.name if entry else full.name)
    return RigidArm(model, name=arm_name, ee_frame=ee_frame, damping=damping, geometry=geometry, source=where)


def robots() -> list[dict]:
    """The named robots: name, DOF, joint kinds and a one-line note (loads each to count DOF)."""
    rows = []
    for entry in ROBOTS.values():
        try:
            arm = load(entry.name, check_meshes=False)
            rows.append({"name": entry.name, "dof": arm.n, "nq": arm.model.nq,
                         "continuous": arm.joint_kinds.count("continuous"),
                         "source": "bundled" if entry.bundled else "example-robot-data", "note": entry.note})
        except (URDFError, UnknownRobotError) as exc:
            rows.append({"name": entry.name, "dof": None, "nq": None, "continuous": None,
                         "source": "unavailable", "note": str(exc)})
    return rows

