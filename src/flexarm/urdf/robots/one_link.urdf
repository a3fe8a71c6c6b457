<?xml version="1.0"?>
<!--
  One-link arm of the thesis (section 2.4.1, Table 2.1), rigid-link part only.

  Table 2.1 gives only the link inertia about the joint axis, J_a = 0.618 kg m^2, and the link damping
  D_a = 0.22 N m s/rad. The geometry is our choice (the thesis gives none): a uniform bar of length
  l = 0.5 m, mass m = 7.416 kg, centre of mass at l/2 = 0.25 m, so that
      J_a = m (l/2)^2 + Izz_c = 7.416 * 0.0625 + 0.1545 = 0.618 kg m^2   (exact).
  The joint axis is vertical (parallel to gravity): the link moves in a horizontal plane and G = 0,
  as in (2.4.5). Motor parameters (J_m, D_m, K_s, G_r) belong to the flexible-joint layer
  (flexarm.flexjoint.thesis.one_link), not to this file.
-->
<robot name="one_link">
  <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.1 1"/></material>
  <link name="base">
    <visual>
      <origin xyz="0 0 -0.06"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="500" velocity="20"/>
    <dynamics damping="0.22" friction="0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="7.416"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.1545" iyz="0" izz="0.1545"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0"/>
      <geometry><box size="0.5 0.04 0.04"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.25 0 0"/>
      <geometry><box size="0.5 0.04 0.04"/></geometry>
    </collision>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link1"/>
    <child link="tip"/>
    <origin xyz="0.5 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
