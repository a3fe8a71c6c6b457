"""Baseline scenarios: the classical laws on the thesis SCARA square and on a flexible panda."""

from __future__ import annotations

import numpy as np

from flexarm.control import MotorPD, PDGravity, RigidComputedTorque
from flexarm.flexjoint import FlexibleJointArm, stiffness_for_frequency, thesis
from flexarm.scenarios import Scenario, scenario
from flexarm.trajectories import cartesian_square, rest_to_rest
from flexarm.urdf import load

#: Thesis sample time (5.7): T = 2 ms.
THESIS_T = 0.002


@scenario("ch5.square_pd", "SCARA square (Table 2.2, literal quintic profile), motor PD of 5.7 (Kp=100, Kv=2), 2 ms")
def square_pd() -> Scenario:
    plant = thesis.scara2()
    return Scenario(
        "ch5.square_pd", plant, MotorPD(plant, kp=100.0, kv=2.0), cartesian_square(profile="literal"),
        {"sample_time": THESIS_T},
        description="Conventional local motor PD u = G Kp (q1d - q2) + G Kv (dq1d - dq2), link-level torque.",
        thesis="R1: PD is stable; max link errors 'almost 2.0 deg', Cartesian '1.0e-3 m' (inconsistent with "
               "each other on this arm: 1e-3 m is about 0.1-0.2 deg).",
    )


@scenario("ch5.square_computed_torque",
          "SCARA square, rigid computed torque on motor encoders (ignores flexibility), 2 ms")
def square_computed_torque() -> Scenario:
    plant = thesis.scara2()
    wn = 30.0  # rad/s closed-loop bandwidth of the rigid design
    return Scenario(
        "ch5.square_computed_torque", plant, RigidComputedTorque(plant, kp=wn**2, kv=2 * wn, feedback="motor"),
        cartesian_square(profile="literal"), {"sample_time": THESIS_T},
        description="Computed torque for the rigid model (2.2.7) with M + Jm, fed by the motor encoders.",
    )


def flexible_panda(frequency: float = 60.0, rotor_inertia: float = 0.5, motor_damping: float = 1.0):
    """Panda with flexible joints: lowest joint mode at ``frequency`` [rad/s], given Jm and Dm."""
    arm = load("panda")
    q0 = np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8])
    ks = stiffness_for_frequency(arm, frequency, rotor_inertia, q1=q0)
    # D: the panda URDF's <dynamics damping> (0.003 N m s/rad), chosen explicitly (no notice; numbers as before)
    return FlexibleJointArm(arm, stiffness=ks, rotor_inertia=rotor_inertia, link_damping=arm.damping,
                            motor_damping=motor_damping, gear_ratio=100.0,
                            name=f"flexible panda ({frequency:g} rad/s)"), q0


def serial_chain_urdf(n: int, length: float = 0.1, mass: float = 0.5) -> str:
    """URDF text of a serial chain of ``n`` revolute links (axes alternating y/x), each a rod of ``mass`` [kg]
    and ``length`` [m] (inertia 1e-3, 1e-3, 1e-4 kg m²), limits ±3 rad: the long-chain case of the numerics
    tests and of the set-up benchmark."""
    parts = [f'<robot name="chain{n}">', '<link name="base"/>']
    for i in range(n):
        parts.append(f'<link name="l{i}"><inertial><origin xyz="0 0 {length / 2}"/><mass value="{mass}"/>'
                     '<inertia ixx="1e-3" iyy="1e-3" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>')
        parent = "base" if i == 0 else f"l{i - 1}"
        axis = "0 1 0" if i % 2 == 0 else "1 0 0"
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
                     f'<origin xyz="0 0 {0 if i == 0 else length}"/><axis xyz="{axis}"/>'
                     '<limit lower="-3" upper="3" effort="100" velocity="2"/></joint>')
    return "\n".join([*parts, "</robot>"])


def serial_chain(n: int) -> FlexibleJointArm:
    """The chain of :func:`serial_chain_urdf` with flexible joints: Ks = 1000 N m/rad, Jm = 1e-3 kg m²,
    D = 0.01 and Dm = 0.1 N m s/rad on every joint (the loader's end-effector notice is silenced: the tip is
    the last link)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = load(serial_chain_urdf(n))
    return FlexibleJointArm(arm, stiffness=1000.0, rotor_inertia=1e-3, link_damping=0.01, motor_damping=0.1)


@scenario("demo.panda_pd_gravity", "panda with flexible joints (60 rad/s), PD + gravity compensation, 1 kHz")
def panda_pd_gravity() -> Scenario:
    plant, q0 = flexible_panda()
    q1 = q0 + np.array([0.5, 0.3, -0.4, 0.4, 0.5, -0.3, 0.6])
    ref = rest_to_rest(q0, q1, 1.5, order=7)
    return Scenario("demo.panda_pd_gravity", plant, PDGravity(plant, kp=400.0, kv=60.0), ref,
                    {"sample_time": 0.001},
                    description="Tomei's PD with gravity compensation on a flexible panda, septic joint move.")
