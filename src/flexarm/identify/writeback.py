"""Writing identified inertial parameters back into a URDF (:func:`write_urdf`).

The link side of an estimate (:attr:`~flexarm.identify.Estimate.pi`, the 10 dynamic parameters per body
[m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz] about each moving joint's frame, π_b = K π) goes into the
``<inertial>`` elements of the source URDF; everything else of the file (joints, limits, geometry and mesh
URIs, materials, transmissions, any other tag) is copied as it is.

Pinocchio merges the links hanging on fixed (or locked) joints into the body of the moving joint above them,
and π is of those merged bodies. So, per moving joint: its child link gets the whole body (mass m, centre of
mass c = h/m at ``<origin xyz>`` with ``rpy="0 0 0"``, the rotational inertia about c in the link frame,
I_c = I_o - m (cᵀc 1 - c cᵀ)), and the links merged into it lose their ``<inertial>`` (a link without one has no
inertia in URDF). Reloaded with the same locked joints, the arm has exactly the estimate's π (to the 17
significant digits written). Links above the first moving joint (the base) are left alone.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from flexarm.errors import ConfigError


def _source_xml(arm, source) -> bytes:
    from flexarm.urdf import _read_source

    if source is None:
        where = str(getattr(arm, "source", "") or "")
        named = re.fullmatch(r"robot '([^']+)' \(.*\)", where)
        if named:
            source = named.group(1)
        elif where and Path(where).is_file():
            source = Path(where)
        else:
            raise ConfigError(f"write_urdf: cannot tell the URDF of {arm.name!r} from its source {where!r}: pass "
                              "source= (a file path, a robot name or the XML)")
    return _read_source(source)[0]


def body_inertial(block) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass c (3,) [m] and rotational inertia about it I_c (3, 3) [kg m²] of one body's ten
    dynamic parameters (m [kg], m c [kg m], I_o [kg m²] about the body frame's origin, in the order
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz): c = (m c) / m, I_c = I_o - m (|c|² 1 - c cᵀ) (parallel-axis theorem).
    The mass must be positive."""
    block = np.asarray(block, dtype=float)
    m = block[0]
    c = block[1:4] / m
    ixx, ixy, iyy, ixz, iyz, izz = block[4:10]
    I_o = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return c, I_o - m * (float(c @ c) * np.eye(3) - np.outer(c, c))


def _fmt(x: float) -> str:
    return repr(float(x))


def write_urdf(arm, estimate, path, *, source=None) -> Path:
    """Write the URDF of ``arm`` with the inertial parameters of ``estimate`` (module docstring).

    Parameters
    ----------
    arm : RigidArm
        The arm the estimate is of (its joints name the URDF joints whose child links get the bodies).
    estimate : Estimate or array_like
        A link-side estimate with a physically consistent ``pi`` (:func:`~flexarm.identify.physical_ls`), or π
        itself, shape (10 n,) [kg, kg m, kg m²].
    path : str or path-like
        The URDF file to write (``.urdf``); mesh URIs are copied as they are (``package://`` ones resolve as
        before, a relative path against the new file's folder).
    source : str or path-like, optional
        The URDF to start from: a file, a robot name of :func:`flexarm.load` or the XML; default from
        ``arm.source`` (the file or catalog robot the arm was loaded from).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ConfigError
        π of the wrong size or not physically consistent, a moving joint the URDF does not have, an unknown
        source.
    """
    from lxml import etree

    from flexarm._io import atomic_write
    from flexarm.identify.estimators import is_physical

    pi = np.asarray(getattr(estimate, "pi", estimate) if not isinstance(estimate, np.ndarray) else estimate,
                    dtype=float)
    if pi is None or pi.shape != arm.pi.shape or not np.all(np.isfinite(pi)):
        raise ConfigError(f"write_urdf needs π of shape {arm.pi.shape}, got {None if pi is None else pi.shape}")
    if not is_physical(pi, tol=1e-8):
        raise ConfigError("write_urdf: the inertial parameters are not physically consistent (use physical_ls)")
    path = Path(os.fspath(path))
    root = etree.fromstring(_source_xml(arm, source), parser=etree.XMLParser(remove_blank_text=False,
                                                                               resolve_entities=False))
    links = {link.get("name"): link for link in root.findall("link")}
    joints = root.findall("joint")
    by_name = {j.get("name"): j for j in joints}
    children = {}
    for j in joints:
        children.setdefault(j.find("parent").get("link"), []).append(j)
    moving = set(arm.joint_names)
    for k, jname in enumerate(arm.joint_names):
        joint = by_name.get(jname)
        if joint is None:
            raise ConfigError(f"write_urdf: the URDF has no joint {jname!r} (joints: {sorted(by_name)})")
        child = joint.find("child").get("link")
        # the links merged into this body: below it through fixed or locked joints
        stack, merged = [child], []
        while stack:
            name = stack.pop()
            for j in children.get(name, []):
                if j.get("name") not in moving:
                    merged.append(j.find("child").get("link"))
                    stack.append(merged[-1])
        block = pi[10 * k:10 * k + 10]
        m = float(block[0])
        if m > 0:
            c, Ic = body_inertial(block)
        else:
            if np.any(block[1:] != 0):
                raise ConfigError(f"write_urdf: body of joint {jname!r} has mass 0 and a non-zero inertia")
            c, Ic = np.zeros(3), np.zeros((3, 3))
        link = links[child]
        old = link.find("inertial")
        new = etree.Element("inertial")
        etree.SubElement(new, "origin", xyz=" ".join(_fmt(x) for x in c), rpy="0 0 0")
        etree.SubElement(new, "mass", value=_fmt(m))
        etree.SubElement(new, "inertia", ixx=_fmt(Ic[0, 0]), ixy=_fmt(Ic[0, 1]), ixz=_fmt(Ic[0, 2]),
                         iyy=_fmt(Ic[1, 1]), iyz=_fmt(Ic[1, 2]), izz=_fmt(Ic[2, 2]))
        new.tail = old.tail if old is not None else None
        if old is not None:
            link.replace(old, new)
        else:
            link.insert(0, new)
        for name in merged:
            el = links[name].find("inertial")
            if el is not None:
                links[name].remove(el)
    text = etree.tostring(root, encoding="unicode")
    return atomic_write(path, '<?xml version="1.0"?>\n' + text + "\n")
