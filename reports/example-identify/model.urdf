<?xml version="1.0"?>
<!--
  Link inertias identified by ftaudit identify from perturbed.mcap
  (least squares under physical consistency (log-det barrier, Newton); layouts joints+base; 17559 contact-free samples; 47 identifiable parameter combinations, 6 of them not excited by the logs and kept at the given model's values).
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
      <origin xyz="0.0027560505931490623 0.00057344082051121695 0.063555517008707901" rpy="0 0 0" />
      <mass value="29.786969568602188" />
      <inertia ixx="0.072540414966642083" ixy="1.142073785860942e-05" ixz="-0.0010391568416834593" iyy="0.07254654190655753" iyz="0.0007971510872581424" izz="2.3648979267308493e-05" />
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
      <origin xyz="0.0088085463510134791 -0.0023578082288813391 -0.0029205267992325362" rpy="0 0 0" />
      <mass value="11.71600760005774" />
      <inertia ixx="0.014252111566320598" ixy="0.003646476644544254" ixz="0.00045670100289680541" iyy="0.040520932911941254" iyz="-0.0069711761466707189" izz="0.040535249424994327" />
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
      <origin xyz="0.00035168272306607069 9.8548047837517184e-05 0.016742392644021085" rpy="0 0 0" />
      <mass value="14.0259578193742" />
      <inertia ixx="0.015379211717291497" ixy="0.0012254636626862021" ixz="-0.0024358869652311194" iyy="0.012756429246687535" iyz="0.0061743708110504961" izz="0.0035897120724014669" />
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
      <origin xyz="0.1604317025151174 0.0019203240511874524 0.0078435474663212726" rpy="0 0 0" />
      <mass value="1.8060077706938416" />
      <inertia ixx="0.00029367633270696201" ixy="0.0025539830757293548" ixz="0.00028651204555769135" iyy="0.022494125308037155" iyz="-3.2535860913712931e-05" izz="0.02278050161109766" />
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
      <origin xyz="-0.0078474727340776731 0.0046151360380143535 0.23878231843323394" rpy="0 0 0" />
      <mass value="2.106330034928976" />
      <inertia ixx="0.034408183149334873" ixy="-1.6006677419069247e-05" ixz="0.0030447447299085861" iyy="0.034676665975825444" iyz="0.00018088406853946238" izz="0.00027038474352389781" />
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
      <origin xyz="0.1106464195772448 -0.026133463180675422 0.0090674366556480687" rpy="0 0 0" />
      <mass value="1.0524415092292565" />
      <inertia ixx="0.0012768345675448624" ixy="-0.0019233815528583184" ixz="0.00033018490014049293" iyy="0.003019255890537656" iyz="0.00021291817236136936" izz="0.0042229875041196862" />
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
      <origin xyz="0.02992725022919324 -0.061072426959657415 0.15150906159982447" rpy="0 0 0" />
      <mass value="0.50458801305582313" />
      <inertia ixx="0.00035912376473563705" ixy="0.00019960770832612039" ixz="-0.00065744040516267513" iyy="0.0016433339617262961" iyz="9.9831326796000729e-05" izz="0.0013448377376072788" />
    </inertial>
  </link>
  <joint name="arm_ee_joint" type="fixed">
    <parent link="arm_7_link" />
    <child link="arm_ee_link" />
    <origin xyz="0 0 0.0824" rpy="0 0 0" />
  </joint>
  <link name="arm_ee_link" />
</robot>
