<?xml version="1.0"?>
<!--
  Two-link SCARA of the thesis (section 2.4.2, Table 2.2), rigid-link part only.

  m = (14.9, 12.04) kg, l = (0.435, 0.265) m, l_c = (0.0738, 0.2115) m, link damping D = 3.154 N m s/rad.
  Both joint axes are vertical (parallel to gravity), so G(q) = 0. Each link is a POINT MASS on the
  link line (zero rotational inertia about its centre of mass): this is what the thesis's Lagrangian
  (2.4.11) and its regressor of section 5.7 assume, and it gives exactly
      M11 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q12)   (2.4.15 with its lc1/lc2 slip corrected)
      M12 = m2 (lc2^2 + l1 lc2 cos q12),  M22 = m2 lc2^2.
  The visual geometry below is for display only and carries no mass.
  Motor parameters (J_m, D_m, K_s, G_r) belong to flexarm.flexjoint.thesis.scara2.
-->
<robot name="scara2">
  <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="blue"><color rgba="0.2 0.45 0.85 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.1 1"/></material>
  <link name="base">
    <visual>
      <origin xyz="0 0 -0.1"/>
      <geometry><cylinder radius="0.07" length="0.2"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="2000" velocity="10"/>
    <dynamics damping="3.154" friction="0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.0738 0 0" rpy="0 0 0"/>
      <mass value="14.9"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.2175 0 0"/>
      <geometry><box size="0.435 0.05 0.04"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.2175 0 0"/>
      <geometry><box size="0.435 0.05 0.04"/></geometry>
    </collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.435 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="1000" velocity="10"/>
    <dynamics damping="3.154" friction="0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.2115 0 0" rpy="0 0 0"/>
      <mass value="12.04"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.1325 0 0.045"/>
      <geometry><box size="0.265 0.04 0.03"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.1325 0 0.045"/>
      <geometry><box size="0.265 0.04 0.03"/></geometry>
    </collision>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.265 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
