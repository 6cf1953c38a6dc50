<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 7 R800, 7-DOF arm, as iiwa_stack describes it (joints iiwa_joint_1..iiwa_joint_7,
  links iiwa_link_0..iiwa_link_7, flange frame iiwa_link_ee).

  Source: github.com/IFL-CAMP/iiwa_stack, commit 44f9d13c1b444d5dc9fd3e43ba60b7d3b2ea2bbb,
  licence BSD-2-Clause (LICENSE there; Copyright Salvatore Virga, Marco Esposito, TU Muenchen).
  Expanded by hand from iiwa_description/urdf/iiwa7.urdf.xacro (robot_name=iiwa, parent world,
  origin 0) with iiwa_description/urdf/iiwa7.xacro and utilities.xacro (PI).

  Dropped: visual and collision meshes, materials, the gazebo and transmission macros, and the
  non-standard <self_collision_checking> capsule of iiwa_link_0.
  INERTIAS ARE APPROXIMATE: the commit that set them (e2bb3ed) says only "from paper"; link 7
  (3.1 kg) is far heavier than the flange link in Drake's models (0.4 kg in its iiwa7, KUKA's
  CAD 0.31 kg quoted in its iiwa14). The effort (300 N m) and velocity (10 rad/s) limits are
  iiwa_stack's placeholders for every joint, not KUKA's data.
-->
<robot name="iiwa7">
  <link name="world" />
  <!--joint between {parent} and link_0-->
  <joint name="world_iiwa_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0" />
    <parent link="world" />
    <child link="iiwa_link_0" />
  </joint>
  <link name="iiwa_link_0">
    <inertial>
      <origin xyz="-0.1 0 0.07" rpy="0 0 0" />
      <mass value="5" />
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03" />
    </inertial>
  </link>
  <!-- joint between link_0 and link_1 -->
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0" />
    <child link="iiwa_link_1" />
    <origin xyz="0 0 0.15" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="300" velocity="10" />
    <safety_controller soft_lower_limit="-2.9321531433504737" soft_upper_limit="2.9321531433504737" k_position="100" k_velocity="2" />
    <dynamics damping="0.5" />
  </joint>
  <link name="iiwa_link_1">
    <inertial>
      <origin xyz="0 -0.03 0.12" rpy="0 0 0" />
      <mass value="3.4525" />
      <inertia ixx="0.02183" ixy="0" ixz="0" iyy="0.007703" iyz="-0.003887" izz="0.02083" />
    </inertial>
  </link>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1" />
    <child link="iiwa_link_2" />
    <origin xyz="0 0 0.19" rpy="1.5707963267948966   0 3.141592653589793" />
    <axis xyz="0 0 1" />
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="300" velocity="10" />
    <safety_controller soft_lower_limit="-2.0594885173533086" soft_upper_limit="2.0594885173533086" k_position="100" k_velocity="2" />
    <dynamics damping="0.5" />
  </joint>
  <link name="iiwa_link_2">
    <inertial>
      <origin xyz="0.0003 0.059 0.042" rpy="0 0 0" />
      <mass value="3.4821" />
      <inertia ixx="0.02076" ixy="0" ixz="-0.003626" iyy="0.02179" iyz="0" izz="0.00779" />
    </inertial>
  </link>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2" />
    <child link="iiwa_link_3" />
    <origin xyz="0 0.21 0" rpy="1.5707963267948966 0 3.141592653589793" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="300" velocity="10" />
    <safety_controller soft_lower_limit="-2.9321531433504737" soft_upper_limit="2.9321531433504737" k_position="100" k_velocity="2" />
    <dynamics damping="0.5" />
  </joint>
  <link name="iiwa_link_3">
    <inertial>
      <origin xyz="0 0.03 0.13" rpy="0 0 0" />
      <mass value="4.05623" />
      <inertia ixx="0.03204" ixy="0" ixz="0" iyy="0.00972" iyz="0.006227" izz="0.03042" />
    </inertial>
  </link>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3" />
    <child link="iiwa_link_4" />
    <origin xyz="0 0 0.19" rpy="1.5707963267948966 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="300" velocity="10" />
    <safety_controller soft_lower_limit="-2.0594885173533086" soft_upper_limit="2.0594885173533086" k_position="100" k_velocity="2" />
    <dynamics damping="0.5" />
  </joint>
  <link name="iiwa_link_4">
    <inertial>
      <origin xyz="0 0.067 0.034" rpy="0 0 0" />
      <mass value="3.4822" />
      <inertia ixx="0.02178" ixy="0" ixz="0" iyy="0.02075" iyz="-0.003625" izz="0.007785" />
    </inertial>
  </link>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4" />
    <child link="iiwa_link_5" />
    <origin xyz="0 0.21 0" rpy="-1.5707963267948966 3.141592653589793 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="300" velocity="10" />
    <safety_controller soft_lower_limit="-2.9321531433504737" soft_upper_limit="2.9321531433504737" k_position="100" k_velocity="2" />
    <dynamics damping="0.5" />
  </joint>
  <link name="iiwa_link_5">
    <inertial>
      <origin xyz="0.0001 0.021 0.076" rpy="0 0 0" />
      <mass value="2.1633" />
      <inertia ixx="0.01287" ixy="0" ixz="0" iyy="0.005708" iyz="-0.003946" izz="0.01112" />
    </inertial>
  </link>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5" />
    <child link="iiwa_link_6" />
    <origin xyz="0 0.06070 0.19" rpy="1.5707963267948966 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="300" velocity="10" />
    <safety_controller soft_lower_limit="-2.0594885173533086" soft_upper_limit="2.0594885173533086" k_position="100" k_velocity="2" />
    <dynamics damping="0.5" />
  </joint>
  <link name="iiwa_link_6">
    <inertial>
      <origin xyz="0 0.0006 0.0004" rpy="0 0 0" />
      <mass value="2.3466" />
      <inertia ixx="0.006509" ixy="0" ixz="0" iyy="0.006259" iyz="0.00031891" izz="0.004527" />
    </inertial>
  </link>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6" />
    <child link="iiwa_link_7" />
    <origin xyz="0 0.081 0.06070" rpy="-1.5707963267948966 3.141592653589793 0" />
    <axis xyz="0 0 1" />
    <limit lower="-3.0543261909900763" upper="3.0543261909900763" effort="300" velocity="10" />
    <safety_controller soft_lower_limit="-3.01941960595019" soft_upper_limit="3.01941960595019" k_position="100" k_velocity="2" />
    <dynamics damping="0.5" />
  </joint>
  <link name="iiwa_link_7">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0" />
      <mass value="3.129" />
      <inertia ixx="0.01464" ixy="0.0005912" ixz="0" iyy="0.01465" iyz="0" izz="0.002872" />
    </inertial>
  </link>
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7" />
    <child link="iiwa_link_ee" />
    <origin xyz="0 0 0.045" rpy="0 0 0" />
  </joint>
  <link name="iiwa_link_ee" />
</robot>
