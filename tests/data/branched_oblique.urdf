<?xml version="1.0"?>
<!-- Test robot for the URDF importer and the Pinocchio oracle: a branched tree with oblique,
     non-unit and negative axes, general (non-diagonal) inertias in rotated inertial frames,
     revolute, continuous and prismatic joints, a massive link and a massless link merged by
     fixed joints, and a movable joint whose parent is a merged link. -->
<robot name="branched_oblique">
  <link name="base">
    <inertial>
      <origin xyz="0.05 -0.02 0.01" rpy="0.3 -0.2 0.5"/>
      <mass value="3.0"/>
      <inertia ixx="0.30" ixy="0.02" ixz="-0.01" iyy="0.25" iyz="0.03" izz="0.35"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 -0.3"/>
    <axis xyz="1 2 -0.5"/>
    <limit lower="-1" upper="1" effort="10" velocity="3"/>
    <dynamics damping="0.1" friction="0.05"/>
  </joint>
  <link name="upper">
    <inertial>
      <origin xyz="0.0 0.15 0.02" rpy="-0.4 0.1 0.7"/>
      <mass value="1.5"/>
      <inertia ixx="0.020" ixy="-0.003" ixz="0.001" iyy="0.012" iyz="0.002" izz="0.018"/>
    </inertial>
  </link>

  <joint name="elbow" type="continuous">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0.0 0.3 0.0" rpy="0.5 0 0.2"/>
    <axis xyz="0 -1 1"/>
  </joint>
  <link name="fore">
    <inertial>
      <origin xyz="0.02 0.1 -0.01" rpy="0.2 0.3 -0.1"/>
      <mass value="0.8"/>
      <inertia ixx="0.008" ixy="0.001" ixz="0.0005" iyy="0.004" iyz="-0.0007" izz="0.007"/>
    </inertial>
  </link>

  <joint name="tool_mount" type="fixed">
    <parent link="fore"/>
    <child link="tool"/>
    <origin xyz="0.01 0.25 0.03" rpy="-0.3 0.4 0.9"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin xyz="0.03 0.0 0.02" rpy="1.0 -0.5 0.3"/>
      <mass value="0.4"/>
      <inertia ixx="0.0020" ixy="0.0002" ixz="-0.0001" iyy="0.0015" iyz="0.0003" izz="0.0025"/>
    </inertial>
  </link>

  <joint name="sensor_mount" type="fixed">
    <parent link="tool"/>
    <child link="sensor_frame"/>
    <origin xyz="0 0 0.05" rpy="0 0 1.5708"/>
  </joint>
  <link name="sensor_frame"/>

  <joint name="slide" type="prismatic">
    <parent link="tool"/>
    <child link="slider"/>
    <origin xyz="0.0 0.05 0.04" rpy="0.2 -0.1 0.4"/>
    <axis xyz="0.3 0.4 0.5"/>
    <limit lower="-0.1" upper="0.1" effort="5" velocity="1"/>
  </joint>
  <link name="slider">
    <inertial>
      <origin xyz="0.01 0.02 0.0" rpy="0 0.6 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0009" ixy="0.0001" ixz="0.0" iyy="0.0008" iyz="0.0001" izz="0.0006"/>
    </inertial>
  </link>

  <joint name="left_hip" type="revolute">
    <parent link="base"/>
    <child link="left"/>
    <origin xyz="-0.1 0.0 -0.2" rpy="0 0.3 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/>
  </joint>
  <link name="left">
    <inertial>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="0.005" ixy="0.0004" ixz="0" iyy="0.006" iyz="0" izz="0.002"/>
    </inertial>
  </link>

  <joint name="left_knee" type="continuous">
    <parent link="left"/>
    <child link="left_tip"/>
    <origin xyz="0 0.02 -0.2" rpy="0.1 0 0"/>
    <axis xyz="1 0 0"/>
  </joint>
  <link name="left_tip">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
</robot>
