<?xml version="1.0"?>
<!-- Test robot: a massless root link (a "footprint" frame) welded to a massive torso, so the free
     base is a merged cluster; a chain with a fixed joint between two massive links in the middle,
     an axis-aligned prismatic joint and a revolute joint about a negative axis. -->
<robot name="merged_root">
  <link name="footprint"/>
  <joint name="footprint_to_torso" type="fixed">
    <parent link="footprint"/>
    <child link="torso"/>
    <origin xyz="0 0 0.4" rpy="0 0 0.3"/>
  </joint>
  <link name="torso">
    <inertial>
      <origin xyz="0.02 0.01 0.1" rpy="0.1 0.2 0.3"/>
      <mass value="5.0"/>
      <inertia ixx="0.20" ixy="0.01" ixz="0.005" iyy="0.25" iyz="-0.01" izz="0.15"/>
    </inertial>
  </link>
  <joint name="lift" type="prismatic">
    <parent link="torso"/>
    <child link="carriage"/>
    <origin xyz="0.1 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.5" effort="100" velocity="1"/>
  </joint>
  <link name="carriage">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.008"/>
    </inertial>
  </link>
  <joint name="carriage_plate" type="fixed">
    <parent link="carriage"/>
    <child link="plate"/>
    <origin xyz="0.05 0.1 0" rpy="0.7 0 -0.2"/>
  </joint>
  <link name="plate">
    <inertial>
      <origin xyz="0.0 0.02 0.01" rpy="0 0.4 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.004" ixy="0.0005" ixz="0" iyy="0.003" iyz="0" izz="0.005"/>
    </inertial>
  </link>
  <joint name="wrist" type="revolute">
    <parent link="plate"/>
    <child link="hand"/>
    <origin xyz="0 0.1 0.02" rpy="0 -0.5 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1" upper="1" effort="5" velocity="2"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0.01 0.05 0" rpy="0.2 0.2 0.2"/>
      <mass value="0.4"/>
      <inertia ixx="0.001" ixy="0.0001" ixz="0.00005" iyy="0.0012" iyz="0" izz="0.0009"/>
    </inertial>
  </link>
</robot>
