"""Shared test cases: arms, moves and initial states of the chapter 3 and 4 Lyapunov checks; test laws."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm import native
from flexarm.control import PDGravity
from flexarm.flexjoint import thesis
from flexarm.protocols import Law
from flexarm.scenarios.baselines import flexible_panda
from flexarm.trajectories import SpeedPattern, rest_to_rest


def link_motor_case(name: str, one_link_offset=(0.05, 0.08)):
    """(plant, reference, x0, horizon [s], extra gains) on one_link, scara2 or the flexible panda.

    ``one_link_offset`` = (q1(0), q2(0)) [rad] of the one-link arm (the initial tracking and spring errors).
    """
    if name == "one_link":
        plant = thesis.one_link()
        q1, q2 = one_link_offset
        return plant, SpeedPattern(3.0, 0.3, dwell=0.4), plant.state([q1], [0.0], [q2]), 0.3, {}
    if name == "scara2":
        plant = thesis.scara2()
        x0 = plant.state(np.array([0.03, -0.02]), None, np.array([0.05, 0.0]))
        return plant, rest_to_rest([0, 0], [0.8, -0.6], 1.0, order=9), x0, 0.3, {}
    plant, q0 = flexible_panda()
    gains = {"kd1": 30.0 * np.diag(plant.arm.M(q0)), "kd2": 20.0}
    return plant, rest_to_rest(q0, q0 + 0.3, 1.0, order=9), plant.state(q0 + 0.02), 0.1, gains


class BlowsAt:
    """PD + gravity that returns NaN from sample ``at`` on (sample index ``at``, counting from 0); it logs
    nothing (no ``internals``), so simulate takes its direct loop for it."""

    measures = frozenset({"q2", "v2"})

    def __init__(self, plant, at, kp=100.0, kv=2.0):
        self.law, self.at, self.k = PDGravity(plant, kp=kp, kv=kv), at, 0

    def reset(self, t, y, r):
        self.k = 0
        self.law.reset(t, y, r)

    def __call__(self, t, y, r):
        u = self.law(t, y, r)
        self.k += 1
        return u * np.nan if self.k > self.at else u


class ZeroTorque(Law):
    """A law that applies no torque (measures q2 only): the plant's own motion, for simulator tests."""

    measures = frozenset({"q2"})

    def __init__(self, n):
        self.n = n

    def __call__(self, t, y, ref):
        return np.zeros(self.n)


def library_or_skip(bindings, what: str):
    """The loaded library of a compiled kernel's bindings module (``bindings.library()``), or skip the test where
    it cannot be built or is disabled (``FLEXARM_NATIVE=0``), naming ``what``."""
    lib = bindings.library() if native.enabled() else None
    if lib is None:
        pytest.skip(f"{what} unavailable (no compiler/headers, or FLEXARM_NATIVE=0)")
    return lib


def assert_same_run(a, b):
    """Two Results of the same run on two paths: the same status, and states, torques and every logged internal
    equal bit for bit."""
    assert a.status == b.status
    assert np.array_equal(a.x, b.x), f"max |dx| {np.abs(a.x - b.x).max():.3g}"
    assert np.array_equal(a.u, b.u)
    assert a.internals.keys() == b.internals.keys()
    for key in a.internals:
        assert np.array_equal(a.internals[key], b.internals[key]), key


#: every 1-DOF joint type the kernels' split Pinocchio passes cover (flexarm/_pinocchio_split.hpp): RZ, RY, RX, a
#: revolute about a tilted axis, prismatic along z and along a tilted axis, with rotated joint origins
MIXED_URDF = """<robot name="mixed">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.02 0 0.1" rpy="0.1 0 0"/><mass value="2"/>
    <inertia ixx="0.03" iyy="0.03" izz="0.015" ixy="0.001" ixz="0" iyz="0.002"/></inertial></link>
  <link name="b"><inertial><origin xyz="0 0.05 0.15"/><mass value="1.5"/>
    <inertia ixx="0.015" iyy="0.012" izz="0.006" ixy="0" ixz="0.001" iyz="0"/></inertial></link>
  <link name="c"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
    <inertia ixx="0.004" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="d"><inertial><origin xyz="0 0 0.05"/><mass value="0.8"/>
    <inertia ixx="0.003" iyy="0.003" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="e"><inertial><origin xyz="0.03 0.02 0.04"/><mass value="0.5"/>
    <inertia ixx="0.002" iyy="0.001" izz="0.0015" ixy="0.0001" ixz="0" iyz="0"/></inertial></link>
  <link name="f"><inertial><origin xyz="0 0 0.02"/><mass value="0.3"/>
    <inertia ixx="0.0005" iyy="0.0005" izz="0.0003" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="rz" type="revolute"><parent link="base"/><child link="a"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <joint name="ry" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.2" rpy="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <joint name="rx" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0 0.1 0.3"/>
    <axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <joint name="tilted" type="revolute"><parent link="c"/><child link="d"/><origin xyz="0.2 0 0" rpy="0 0.2 0.1"/>
    <axis xyz="0.6 0 0.8"/><limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
  <joint name="slide" type="prismatic"><parent link="d"/><child link="e"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-0.2" upper="0.2" effort="100" velocity="1"/></joint>
  <joint name="slide_tilted" type="prismatic"><parent link="e"/><child link="f"/><origin xyz="0 0.05 0"/>
    <axis xyz="0.8 0.6 0"/><limit lower="-0.2" upper="0.2" effort="100" velocity="1"/></joint>
</robot>"""


def mixed_arm():
    """A flexible-joint arm on :data:`MIXED_URDF` (its joint kinds checked)."""
    import warnings

    from flexarm.flexjoint import FlexibleJointArm
    from flexarm.urdf import load

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the loader's end-effector notice
        arm = load(MIXED_URDF)
    kinds = {arm.model.joints[j].shortname() for j in range(1, arm.model.njoints)}
    assert kinds == {"JointModelRZ", "JointModelRY", "JointModelRX", "JointModelRevoluteUnaligned",
                     "JointModelPZ", "JointModelPrismaticUnaligned"}
    return FlexibleJointArm(arm, stiffness=800.0, rotor_inertia=1e-3, link_damping=0.02, motor_damping=0.1)
