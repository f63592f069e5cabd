<?xml version="1.0"?>
<!-- A test arm: a general axis, a rotated inertial, a fixed child with its own rotated
     inertial lumped into the moving link, a prismatic joint along x, a continuous joint
     about -y, a transmission and a massless tool link that becomes a point. -->
<robot name="Test Arm-1">
  <link name="base"/>
  <link name="l1">
    <inertial>
      <origin xyz="0.05 0.0 0.1" rpy="0.3 -0.2 0.5"/>
      <mass value="2.0"/>
      <inertia ixx="0.03" ixy="0.001" ixz="-0.002" iyy="0.025" iyz="0.0015" izz="0.02"/>
    </inertial>
  </link>
  <joint name="j1" type="revolute">
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="l1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="150" velocity="3.0"/>
    <dynamics damping="5.0"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="0.1 0.02 -0.03" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="j2" type="revolute">
    <origin xyz="0.2 0.1 0" rpy="0.1 0.2 0.3"/>
    <parent link="l1"/>
    <child link="l2"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-1.5" upper="1.5" effort="80" velocity="3.0"/>
  </joint>
  <link name="l2_bracket">
    <inertial>
      <origin xyz="0.02 -0.01 0.05" rpy="0.4 0.1 -0.3"/>
      <mass value="0.7"/>
      <inertia ixx="0.004" ixy="0.0002" ixz="0" iyy="0.003" iyz="-0.0001" izz="0.005"/>
    </inertial>
  </link>
  <joint name="bracket_mount" type="fixed">
    <origin xyz="0.3 0 0" rpy="0 1.2 0"/>
    <parent link="l2"/>
    <child link="l2_bracket"/>
  </joint>
  <link name="slider">
    <inertial>
      <origin xyz="0.0 0.01 0.02" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0015"/>
    </inertial>
  </link>
  <joint name="j3" type="prismatic">
    <origin xyz="0 0 0.05" rpy="0 0 0.7"/>
    <parent link="l2_bracket"/>
    <child link="slider"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.2" effort="50" velocity="0.5"/>
    <dynamics damping="2.0" friction="0.5"/>
  </joint>
  <link name="Tool-0"/>
  <joint name="tool_mount" type="fixed">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="slider"/>
    <child link="Tool-0"/>
  </joint>
  <link name="l4">
    <inertial>
      <origin xyz="0.0 0.0 0.04" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0002"/>
    </inertial>
  </link>
  <joint name="j4" type="continuous">
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <parent link="slider"/>
    <child link="l4"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <link name="flange"/>
  <joint name="flange_mount" type="fixed">
    <origin xyz="0 0 0.08" rpy="0.5 0 0"/>
    <parent link="l4"/>
    <child link="flange"/>
  </joint>
  <transmission name="t1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="j1"/>
    <actuator name="m1"><mechanicalReduction>100</mechanicalReduction></actuator>
  </transmission>
</robot>
