<?xml version="1.0"?>
<!--
  Link inertias identified by ftaudit identify from perturbed.mcap
  (least squares under physical consistency (log-det barrier, Newton); layouts joints+base; 17623 contact-free samples; 47 identifiable parameter combinations, 3 of them not excited by the logs and kept at the given model's values).
  Only the base parameter combinations are identified: each body here is one physically consistent choice among those with the same combinations (the closest to the given model), not a measurement of that link alone. identify.json lists the combinations.
-->
<robot name="lwa4d">
  <link name="arm_base_link" />
  <joint name="arm_1_joint" type="revolute">
    <parent link="arm_base_link" />
    <child link="arm_1_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="-3.121592653589793" upper="3.121592653589793" effort="216" velocity="0.43633" />
  </joint>
  <link name="arm_1_link">
    <inertial>
      <origin xyz="0.0017896400779928486 -0.00050548331264110933 0.040732795906784539" rpy="0 0 0" />
      <mass value="45.048076836286654" />
      <inertia ixx="0.14911358852796103" ixy="-1.1844803574291734e-05" ixz="-0.0012840100476992802" iyy="0.14911195784390929" iyz="-0.0013754338453334132" izz="2.374567896963801e-05" />
    </inertial>
  </link>
  <joint name="arm_2_joint" type="revolute">
    <parent link="arm_1_link" />
    <child link="arm_2_link" />
    <origin xyz="0 0 0.24" rpy="-1.5707963267948966 -1.5707963267948966 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.12" upper="2.12" effort="216" velocity="0.43633" />
  </joint>
  <link name="arm_2_link">
    <inertial>
      <origin xyz="0.0030762360693513116 -0.00093134057257059501 0.00015724305022776617" rpy="0 0 0" />
      <mass value="27.857975426292651" />
      <inertia ixx="0.013604480222145367" ixy="-0.0021757049893716502" ixz="0.0039399034645281892" iyy="0.059141899923561871" iyz="-0.006408737022192198" izz="0.0603986814630912" />
    </inertial>
  </link>
  <joint name="arm_3_joint" type="revolute">
    <parent link="arm_2_link" />
    <child link="arm_3_link" />
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966" />
    <axis xyz="0 0 1" />
    <limit lower="-3.121592653589793" upper="3.121592653589793" effort="81.5" velocity="0.4189" />
  </joint>
  <link name="arm_3_link">
    <inertial>
      <origin xyz="0.00017591648767225333 -0.00034051505435235991 0.012541509385943349" rpy="0 0 0" />
      <mass value="29.396579101604853" />
      <inertia ixx="0.048803409888271226" ixy="-0.00032962277388458528" ixz="0.0031582064417058188" iyy="0.048484118528912039" iyz="0.0050387360710072906" izz="0.0007324968878484713" />
    </inertial>
  </link>
  <joint name="arm_4_joint" type="revolute">
    <parent link="arm_3_link" />
    <child link="arm_4_link" />
    <origin xyz="0 0 0.328" rpy="-1.5707963267948966 -1.5707963267948966 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.16" upper="2.16" effort="81.5" velocity="0.4189" />
  </joint>
  <link name="arm_4_link">
    <inertial>
      <origin xyz="0.21490804044844089 0.0011155345956897359 0.0085857305830499293" rpy="0 0 0" />
      <mass value="2.9861207878679172" />
      <inertia ixx="0.0018400697949930581" ixy="0.0055738047880598898" ixz="0.0038301313988761761" iyy="0.025446426565546687" iyz="-0.00085887524565493166" izz="0.026106115807092573" />
    </inertial>
  </link>
  <joint name="arm_5_joint" type="revolute">
    <parent link="arm_4_link" />
    <child link="arm_5_link" />
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966" />
    <axis xyz="0 0 1" />
    <limit lower="-3.121592653589793" upper="3.121592653589793" effort="20.7" velocity="0.43633" />
  </joint>
  <link name="arm_5_link">
    <inertial>
      <origin xyz="-0.03225349885954186 0.045792032817833235 0.25920887703814427" rpy="0 0 0" />
      <mass value="0.52638835489953906" />
      <inertia ixx="0.019804575735305266" ixy="0.0001469019237907151" ixz="0.0011961721823868614" iyy="0.01915091315282183" iyz="0.0024299154522677028" izz="0.0011194183744182541" />
    </inertial>
  </link>
  <joint name="arm_6_joint" type="revolute">
    <parent link="arm_5_link" />
    <child link="arm_6_link" />
    <origin xyz="0 0 0.323" rpy="-1.5707963267948966 -1.5707963267948966 0" />
    <axis xyz="0 0 1" />
    <limit lower="-2.07" upper="2.07" effort="15" velocity="1.2566" />
  </joint>
  <link name="arm_6_link">
    <inertial>
      <origin xyz="0.10844584452399425 -0.030358258983305773 -0.0049592671139904298" rpy="0 0 0" />
      <mass value="0.89898175782830936" />
      <inertia ixx="0.00058688657972112267" ixy="-0.0014822331748318188" ixz="-0.00062324890292076861" iyy="0.0044936145064428511" iyz="-0.00020969373631209005" izz="0.0049041553619922906" />
    </inertial>
  </link>
  <joint name="arm_7_joint" type="revolute">
    <parent link="arm_6_link" />
    <child link="arm_7_link" />
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966" />
    <axis xyz="0 0 1" />
    <limit lower="-2.94" upper="2.94" effort="15" velocity="1.2566" />
  </joint>
  <link name="arm_7_link">
    <inertial>
      <origin xyz="0.021626205139195272 -0.04406064997002139 0.1357671565198115" rpy="0 0 0" />
      <mass value="0.70172147593384726" />
      <inertia ixx="0.00054779027974545015" ixy="9.8098701396230723e-05" ixz="-0.0011130950008207672" iyy="0.0028231667445155536" iyz="4.7864952502879414e-05" izz="0.0022839053814809893" />
    </inertial>
  </link>
  <joint name="arm_ee_joint" type="fixed">
    <parent link="arm_7_link" />
    <child link="arm_ee_link" />
    <origin xyz="0 0 0.0824" rpy="0 0 0" />
  </joint>
  <link name="arm_ee_link" />
</robot>
