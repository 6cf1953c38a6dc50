<?xml version="1.0"?>
<!--
  SCHUNK LWA 4D, 7-DOF arm (kinematics of the arm in the ftaudit reference report).
  Kinematics, limits, efforts and velocities from the public schunk_description (Apache-2.0),
  all joints revolute about their local z. EE (arm_ee_link) height at q = 0: 0.9734 m.

  INERTIAS ARE APPROXIMATE. The public description has placeholder inertias only; the masses
  here (3.6, 2.0, 2.0, 1.2, 1.2, 1.9, 0.05 kg) and the primitive shapes come from an older
  revision, with each COM placed on the link's own segment (toward the next joint origin).
  Replace them with identified values (load your own URDF or DH table) for quantitative work.
  The base link carries no inertia: its constant weight is part of the base sensor's tare.
-->
<robot name="lwa4d">
  <link name="arm_base_link"/>
  <joint name="arm_1_joint" type="revolute">
    <parent link="arm_base_link"/>
    <child link="arm_1_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.121592653589793" upper="3.121592653589793" effort="216" velocity="0.43633"/>
  </joint>
  <link name="arm_1_link">
    <!-- approximate: 3.6 kg, cylinder r=0.06 L=0.15 ending at joint 2 (z 0.090..0.240) -->
    <inertial>
      <origin xyz="0 0 0.165" rpy="0 0 0"/>
      <mass value="3.6"/>
      <inertia ixx="0.00999" ixy="0" ixz="0" iyy="0.00999" iyz="0" izz="0.00648"/>
    </inertial>
  </link>
  <joint name="arm_2_joint" type="revolute">
    <parent link="arm_1_link"/>
    <child link="arm_2_link"/>
    <origin xyz="0 0 0.24" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.12" upper="2.12" effort="216" velocity="0.43633"/>
  </joint>
  <link name="arm_2_link">
    <!-- approximate: 2.0 kg, cylinder r=0.06 L=0.15 from joint 2/3 along the joint-3 axis (local +x) -->
    <inertial>
      <origin xyz="0.075 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0036" ixy="0" ixz="0" iyy="0.00555" iyz="0" izz="0.00555"/>
    </inertial>
  </link>
  <joint name="arm_3_joint" type="revolute">
    <parent link="arm_2_link"/>
    <child link="arm_3_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.121592653589793" upper="3.121592653589793" effort="81.5" velocity="0.4189"/>
  </joint>
  <link name="arm_3_link">
    <!-- approximate: 2.0 kg, cylinder r=0.06 L=0.20 ending at joint 4 (z 0.128..0.328) -->
    <inertial>
      <origin xyz="0 0 0.228" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.008466666667" ixy="0" ixz="0" iyy="0.008466666667" iyz="0" izz="0.0036"/>
    </inertial>
  </link>
  <joint name="arm_4_joint" type="revolute">
    <parent link="arm_3_link"/>
    <child link="arm_4_link"/>
    <origin xyz="0 0 0.328" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.16" upper="2.16" effort="81.5" velocity="0.4189"/>
  </joint>
  <link name="arm_4_link">
    <!-- approximate: 1.2 kg, cylinder r=0.06 L=0.15 from joint 4/5 along the joint-5 axis (local +x) -->
    <inertial>
      <origin xyz="0.075 0 0" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00216" ixy="0" ixz="0" iyy="0.00333" iyz="0" izz="0.00333"/>
    </inertial>
  </link>
  <joint name="arm_5_joint" type="revolute">
    <parent link="arm_4_link"/>
    <child link="arm_5_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.121592653589793" upper="3.121592653589793" effort="20.7" velocity="0.43633"/>
  </joint>
  <link name="arm_5_link">
    <!-- approximate: 1.2 kg, cylinder r=0.06 L=0.15 ending at joint 6 (z 0.173..0.323) -->
    <inertial>
      <origin xyz="0 0 0.248" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00333" ixy="0" ixz="0" iyy="0.00333" iyz="0" izz="0.00216"/>
    </inertial>
  </link>
  <joint name="arm_6_joint" type="revolute">
    <parent link="arm_5_link"/>
    <child link="arm_6_link"/>
    <origin xyz="0 0 0.323" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.07" upper="2.07" effort="15" velocity="1.2566"/>
  </joint>
  <link name="arm_6_link">
    <!-- approximate: 1.9 kg, sphere r=0.05 centred at the wrist centre (joints 6/7) -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.9"/>
      <inertia ixx="0.0019" ixy="0" ixz="0" iyy="0.0019" iyz="0" izz="0.0019"/>
    </inertial>
  </link>
  <joint name="arm_7_joint" type="revolute">
    <parent link="arm_6_link"/>
    <child link="arm_7_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.94" upper="2.94" effort="15" velocity="1.2566"/>
  </joint>
  <link name="arm_7_link">
    <!-- approximate: 0.05 kg, cylinder r=0.04 L=0.0824 from joint 7 to the flange -->
    <inertial>
      <origin xyz="0 0 0.0412" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="4.8290667e-05" ixy="0" ixz="0" iyy="4.8290667e-05" iyz="0" izz="4e-05"/>
    </inertial>
  </link>
  <joint name="arm_ee_joint" type="fixed">
    <parent link="arm_7_link"/>
    <child link="arm_ee_link"/>
    <origin xyz="0 0 0.0824" rpy="0 0 0"/>
  </joint>
  <link name="arm_ee_link"/>
</robot>
