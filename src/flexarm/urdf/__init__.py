"""Loading arms: a file path, a URDF XML string, a bundled thesis robot or an example-robot-data name.

>>> import flexarm as fa
>>> arm = fa.load("scara2")            # bundled, thesis Table 2.2
>>> arm = fa.load("panda")             # example-robot-data, finger joints locked
>>> arm = fa.load("/path/to/my.urdf", package_dirs=["/path/to/share"])  # doctest: +SKIP

Every URDF goes through the hardened reader and checks of ``flexarm/urdf/_checks.py`` and yourdfpy's
validation before Pinocchio builds the model; the visual/collision geometry is built lazily, on first
use of ``arm.visual_model``.

What the loader decides on its own is said once, as a :class:`URDFNotice` warning, and recorded on the
arm (``arm.load_notices``): mimic joints locked, the end-effector frame chosen, geometry left out for
mesh files that are not there (``check_meshes=False``; the viewer draws a box per such link).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from flexarm.dynamics import RigidArm
from flexarm.errors import ConfigError, UnknownRobotError, URDFError
from flexarm.urdf import _checks
from flexarm.urdf.catalog import ROBOTS, RobotEntry, entry_path, erd_share_dir, lookup

__all__ = ["PLACEHOLDER_SUFFIX", "ROBOTS", "URDFNotice", "load", "robots"]

#: Name suffix of the visual geometry drawn for a link whose mesh file is missing (its primitive collision
#: shape if it has one, else a box with the link's mass and inertia; a 2 cm cube for a link without mass).
PLACEHOLDER_SUFFIX = "__placeholder"


class URDFNotice(UserWarning):
    """A choice the loader made on its own (mimic joints locked, end-effector frame, geometry left out)."""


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


def _mimic_joints(root: etree._Element, where: str) -> dict[str, tuple[str, float, float]]:
    """{mimic joint: (joint it follows, multiplier, offset)} of the moving joints with a ``<mimic>``."""
    joints = {j.get("name"): j for j in root.findall("joint")}
    out = {}
    for name, joint in joints.items():
        mimic = joint.find("mimic")
        if mimic is None or joint.get("type") == "fixed":
            continue
        leader = mimic.get("joint")
        if not leader or leader not in joints:
            raise URDFError(f"{where}: joint {name!r} mimics joint {leader!r}, which does not exist")
        if joints[leader].get("type") == "fixed":
            raise URDFError(f"{where}: joint {name!r} mimics joint {leader!r}, which is fixed")
        out[name] = (leader, float(mimic.get("multiplier", "1")), float(mimic.get("offset", "0")))
    for name in out:  # mimic chains must end at a joint that mimics nothing
        seen, j = [name], out[name][0]
        while j in out:
            if j in seen:
                raise URDFError(f"{where}: mimic joints {seen} follow each other in a cycle")
            seen.append(j)
            j = out[j][0]
    return out


def _set_position(model: pin.Model, q: np.ndarray, joint: str, value: float) -> None:
    """Put 1-DOF ``joint`` at ``value`` [rad or m] in Pinocchio configuration ``q`` (continuous: cos, sin)."""
    jid = model.getJointId(joint)
    i = model.idx_qs[jid]
    if model.joints[jid].nq == 2:
        q[i: i + 2] = np.cos(value), np.sin(value)
    else:
        q[i] = value


def _position(model: pin.Model, q: np.ndarray, joint: str) -> float:
    jid = model.getJointId(joint)
    i = model.idx_qs[jid]
    return float(np.arctan2(q[i + 1], q[i])) if model.joints[jid].nq == 2 else float(q[i])


def _mimic_order(mimics: dict[str, tuple[str, float, float]]) -> list[str]:
    """Mimic joints ordered so that every leader comes before its followers."""
    order: list[str] = []

    def visit(j):
        if j in mimics and j not in order:
            visit(mimics[j][0])
            order.append(j)

    for j in mimics:
        visit(j)
    return order


def _lock_mimics(full: pin.Model, mimics, locked: list[str], positions: dict, where: str,
                 notices: list[str]) -> list[str]:
    """Joints to lock because of mimic coupling: every mimic joint and the joint it follows.

    flexarm's arms have independent 1-DOF joints, so a coupled mechanism (a parallel gripper) is held still:
    the leader at its neutral position (or ``locked_positions``), each mimic joint at
    ``multiplier * leader + offset``. Appends the notice; returns the joints to add to ``locked``.
    """
    if not mimics:
        return []
    for follower in mimics:
        if follower in positions:
            raise ConfigError(f"locked_positions names {follower!r}, a mimic joint of {mimics[follower][0]!r}: "
                              f"it is held at multiplier * {mimics[follower][0]!r} + offset; set that joint instead")
    leaders = []
    for follower in mimics:
        j = follower
        while j in mimics:
            j = mimics[j][0]
        if j not in leaders:
            leaders.append(j)
    joints = [j for j in [*leaders, *mimics] if full.existJointName(j)]
    add = [j for j in joints if j not in locked]
    add += [j for j in positions if j in leaders and j not in locked and j not in add]
    if add:
        held = ", ".join(f"{j}={positions.get(j, 0.0):g}" for j in leaders)
        notices.append(f"{where}: mimic joints {sorted(mimics)} (a coupled mechanism such as a gripper) are not "
                       f"modelled as DOFs: locked them and the joint(s) they follow {leaders} ({held}; the mimic "
                       "joints at multiplier * leader + offset); pass locked_positions={joint: q} to hold them "
                       "elsewhere")
    return list(dict.fromkeys(add))


def _geometry_without(root: etree._Element, missing) -> tuple[str, dict]:
    """The URDF text without the visual/collision elements (or textures) whose files are missing, and
    {link: (mass, com placement, inertia)} of the links left without any visual."""
    root = etree.fromstring(etree.tostring(root))  # a copy: the dynamics model keeps the full file
    drop = {(ref.link, ref.uri, ref.element.tag) for ref in missing}
    stripped: set[str] = set()
    for link in root.findall("link"):
        for elem in list(link.iter("mesh", "texture")):
            if (link.get("name"), elem.get("filename"), elem.tag) not in drop:
                continue
            if elem.tag == "texture":
                elem.getparent().remove(elem)
                continue
            owner = elem
            while owner.tag not in ("visual", "collision"):
                owner = owner.getparent()
            if owner.tag == "visual":
                stripped.add(link.get("name"))
            owner.getparent().remove(owner)
    for material in root.findall("material"):  # robot-level materials with a missing texture
        for tex in list(material.iter("texture")):
            if (None, tex.get("filename"), "texture") in drop:
                tex.getparent().remove(tex)
    placeholders = {}
    for link in root.findall("link"):
        name = link.get("name")
        if name in stripped and link.find("visual") is None:
            placeholders[name] = _inertial_of(link)
    return etree.tostring(root, encoding="unicode"), placeholders


def _owner_tag(elem: etree._Element) -> str | None:
    """"visual" or "collision": the element a <mesh> belongs to (None for a texture or a stray mesh)."""
    while elem is not None and elem.tag not in ("visual", "collision"):
        elem = elem.getparent()
    return None if elem is None else elem.tag


def _inertial_of(link: etree._Element) -> tuple[float, pin.SE3, np.ndarray]:
    inertial = link.find("inertial")
    mass, inertia, placement = 0.0, np.zeros((3, 3)), pin.SE3.Identity()
    if inertial is None:
        return mass, placement, inertia
    origin = inertial.find("origin")
    if origin is not None:
        xyz = np.array([float(t) for t in (origin.get("xyz") or "0 0 0").split()])
        rpy = np.array([float(t) for t in (origin.get("rpy") or "0 0 0").split()])
        placement = pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)
    if inertial.find("mass") is not None:
        mass = float(inertial.find("mass").get("value", "0"))
    if inertial.find("inertia") is not None:
        inertia = _checks.inertia_matrix(inertial.find("inertia"))
    return mass, placement, inertia


def _add_placeholder(model: pin.Model, geoms: list, link: str, mass: float, com: pin.SE3,
                     inertia: np.ndarray) -> None:
    """The visual stand-in of a link whose mesh is missing: its first primitive collision shape (box,
    cylinder, sphere, capsule) if it has one, else a box with the link's mass and inertia (uniform density,
    principal axes) at its centre of mass."""
    import coal

    fid = model.getFrameId(link, pin.BODY)
    for g in geoms[1].geometryObjects:
        if g.parentFrame == fid and isinstance(g.geometry, coal.ShapeBase):
            obj = pin.GeometryObject(link + PLACEHOLDER_SUFFIX, g.parentJoint, fid, g.placement, g.geometry)
            obj.meshColor = np.array([0.7, 0.7, 0.72, 1.0])
            geoms[0].addGeometryObject(obj)
            return
    rotation = np.eye(3)
    if mass > 0 and np.abs(inertia).max() > 0:
        moments, rotation = np.linalg.eigh(inertia)
        if np.linalg.det(rotation) < 0:
            rotation[:, 0] *= -1
        sides = np.sqrt(np.maximum(6.0 * (moments.sum() - 2.0 * moments) / mass, 0.0))
        sides = np.maximum(sides, 0.05 * sides.max())
    else:
        sides = np.full(3, 0.02)
    frame = model.frames[fid]
    placement = frame.placement * com * pin.SE3(rotation, np.zeros(3))
    obj = pin.GeometryObject(link + PLACEHOLDER_SUFFIX, frame.parentJoint, fid, placement, coal.Box(*sides))
    obj.meshColor = np.array([0.7, 0.7, 0.72, 1.0])
    geoms[0].addGeometryObject(obj)


def _read_source(source) -> tuple[bytes, str, Path | None, RobotEntry | None]:
    """(xml bytes, description for messages, folder of the file, catalogue entry)."""
    if isinstance(source, Path):
        path = source
    elif isinstance(source, str):
        if source.lstrip("\ufeff").lstrip().startswith("<"):  # a byte-order mark does not make XML a path
            text = source.lstrip("\ufeff")
            try:
                return text.encode("utf-8"), "URDF string", None, None
            except UnicodeEncodeError as exc:
                raise URDFError(f"URDF string: character {exc.start} is a lone surrogate "
                                f"U+{ord(text[exc.start]):04X}, which is not text (no XML can hold it)") from None
        if any("\ud800" <= c <= "\udfff" for c in source):
            raise URDFError(f"the robot source {source!r} holds a lone surrogate: it is neither a file name nor XML")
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
         name: str | None = None, mimic: str = "lock") -> RigidArm:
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
        robots (e.g. the panda's fingers), none otherwise. Pass ``()`` to lock nothing. Mimic joints
        (``<mimic>``: a parallel gripper, a coupled linkage) and the joints they follow are always locked,
        since flexarm's joints are independent: one :class:`URDFNotice` lists them (none when
        ``locked_joints`` already holds them all). A mimic of a missing or fixed joint is a URDFError.
    locked_positions : mapping joint name -> position, optional
        Where locked joints are held [rad or m] (default: Pinocchio's neutral configuration); a mimic
        joint is held at ``multiplier * leader + offset`` of the joint it follows.
    ee_frame : str, optional
        End-effector frame. Default: the catalogue's choice, else
        :func:`flexarm.dynamics.tip_frame` (the tip of the chain of moving joints, never a sensor or
        camera frame), said in a :class:`URDFNotice`.
    damping : float or (n,) array, optional
        Link viscous damping D [N m s/rad]; default: the URDF's ``<dynamics damping>``.
    mimic : {"lock", "free"}
        ``"lock"`` (default): mimic joints and the joints they follow are locked (see ``locked_joints``).
        ``"free"``: each mimic joint is an independent DOF (the coupling is ignored; said in a notice).
    name : str, optional
        Display name of the arm (default: the catalogue's name for a named robot, else the URDF's robot name).
    check_meshes : bool
        Refuse a URDF whose mesh or texture files are missing (default True). With False they are left
        out of the geometry (one notice; ``arm.placeholder_links`` lists the links the viewer draws as
        boxes sized from their inertia). Absolute ``file:///.../share/<pkg>/<path>`` URIs (xacro output)
        resolve as ``package://<pkg>/<path>`` in ``package_dirs``; any other absolute path or ``..`` is
        refused either way.

    Returns
    -------
    RigidArm
        With ``load_notices`` (what the loader decided on its own) and ``placeholder_links``.

    Raises
    ------
    URDFError
        Unsafe or inconsistent XML, numbers urdfdom would not read (see ``flexarm/urdf/_checks.py``),
        anything urdfdom reports while building, mesh paths escaping the package folders.
    """
    xml, where, base_dir, entry = _read_source(source)
    root = _checks.parse_xml(xml, where)
    _checks.check_attribute_counts(root, where)
    _checks.check_tree(root, where)
    _checks.check_numbers(root, where)
    _checks.check_joints(root, where)
    _checks.check_inertials(root, where)
    if mimic not in ("lock", "free"):
        raise ConfigError(f"mimic must be 'lock' or 'free', got {mimic!r}")
    mimics = _mimic_joints(root, where)
    dirs = [Path(d) for d in (package_dirs or ())]
    share = erd_share_dir()
    if share is not None:
        dirs.append(share)
    meshes = _checks.resolve_meshes(root, where, dirs, base_dir, check_exists=check_meshes)
    _yourdfpy_validate(root, where)
    renamed = _rename_joints_clashing_with_links(root)
    mimics = {renamed.get(j, j): (renamed.get(p, p), k, o) for j, (p, k, o) in mimics.items()}
    for ref in meshes:  # hand Pinocchio absolute, already-checked paths
        if ref.path is not None:
            ref.element.set("filename", str(ref.path))
    xml_text = etree.tostring(root, encoding="unicode")
    with _native_stderr() as said:
        try:
            full = pin.buildModelFromXML(xml_text)
        except (RuntimeError, ValueError) as exc:
            full, failure = None, exc
    detail = " ".join(line.strip() for line in said[0].splitlines()
                      if line.strip() and not line.strip().startswith("at line "))
    if full is None:
        raise URDFError(f"{where}: Pinocchio/urdfdom cannot build the model: {failure}"
                        + (f" ({detail})" if detail else ""))
    if detail:  # urdfdom built a model but said something: it dropped or changed what it could not read
        raise URDFError(f"{where}: urdfdom reported a problem while reading the URDF, so the model it built "
                        f"would not be the file's (e.g. a link's whole <inertial> dropped): {detail[:600]}")

    notices: list[str] = []
    if locked_joints is None:
        locked_joints = entry.locked_joints if entry else ()
    locked_joints = [renamed.get(j, j) for j in locked_joints]
    unknown = [j for j in locked_joints if not full.existJointName(j)]
    if unknown:
        raise ConfigError(f"locked_joints names unknown joints {unknown}; joints: {list(full.names[1:])}")
    positions = {renamed.get(j, j): v for j, v in (locked_positions or {}).items()}
    if mimic == "lock":
        mimic_locked = _lock_mimics(full, mimics, locked_joints, positions, where, notices)
    else:
        mimic_locked = []
        free = sorted(j for j in mimics if j not in locked_joints)
        if free:
            notices.append(f"{where}: mimic joints {free} are independent DOFs (mimic='free': their coupling to "
                           f"{sorted({mimics[j][0] for j in free})} is ignored)")
        mimics = {j: v for j, v in mimics.items() if j in locked_joints and v[0] in locked_joints}
    locked_joints = list(locked_joints) + mimic_locked
    q_ref = pin.neutral(full)
    for jname, value in positions.items():
        if jname not in locked_joints:
            raise ConfigError(f"locked_positions names {jname!r}, which is not in locked_joints {list(locked_joints)}")
        _set_position(full, q_ref, jname, float(value))
    for follower in _mimic_order(mimics):  # a mimic joint is held where its leader puts it
        if follower in locked_joints and full.existJointName(follower):
            leader, mult, off = mimics[follower]
            _set_position(full, q_ref, follower, mult * _position(full, q_ref, leader) + off)
    ids = [full.getJointId(j) for j in locked_joints]
    model = pin.buildReducedModel(full, ids, q_ref) if ids else full

    missing = [ref for ref in meshes if ref.path is None]
    geom_text, placeholders = _geometry_without(root, missing) if missing else (xml_text, {})
    if missing:
        links = sorted({ref.link or "?" for ref in missing})
        notices.append(f"{where}: {len(missing)} mesh/texture file(s) not found (check_meshes=False): the "
                       f"geometry of link(s) {links} is left out; the viewer draws each link's collision primitive "
                       "or a box with its inertia")

    def geometry():
        geoms = [pin.buildGeomFromUrdfString(full, geom_text, kind, package_dirs=[str(d) for d in dirs])
                 for kind in (pin.VISUAL, pin.COLLISION)]
        for link, spec in placeholders.items():
            _add_placeholder(full, geoms, link, *spec)
        if ids:
            _, geoms = pin.buildReducedModel(full, geoms, ids, q_ref)
        return tuple(geoms)

    if ee_frame is None and entry is not None:
        ee_frame = entry.ee_frame
    arm_name = name or (entry.name if entry else full.name)
    arm = RigidArm(model, name=arm_name, ee_frame=ee_frame, damping=damping, geometry=geometry, source=where)
    if ee_frame is None:
        tip = model.frames[model.getFrameId(arm.ee_frame)]
        notices.append(f"{where}: end-effector frame {arm.ee_frame!r} (the tip of the chain of moving joints, "
                       f"fixed on joint {model.names[tip.parentJoint]!r}); pass ee_frame= to choose another")
    arm.load_notices = tuple(notices)
    arm.placeholder_links = tuple(placeholders)
    arm.missing_collision_links = tuple(sorted({ref.link or "?" for ref in missing
                                                if _owner_tag(ref.element) == "collision"}))
    if notices:
        warnings.warn("flexarm.load: " + "\n  ".join(notices), URDFNotice, stacklevel=2)
    return arm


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

