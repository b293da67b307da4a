<?xml version="1.0"?>
<!-- arm3 in URDF; arm3.xml (MJCF) and arm3.sdf (SDF) describe the same robot (tests/test_robot_formats.py). -->
<robot name="arm3">
  <link name="base">
    <inertial><origin xyz="0.01 -0.02 0.03"/><mass value="2"/>
      <inertia ixx="0.05" iyy="0.06" izz="0.07" ixy="0.001" ixz="-0.002" iyz="0.003"/></inertial>
  </link>
  <link name="link1">
    <inertial><origin xyz="0 0 0.15"/><mass value="1"/>
      <inertia ixx="0.02" iyy="0.021" izz="0.005" ixy="0" ixz="0.0005" iyz="0"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.5"/>
      <inertia ixx="0.001" iyy="0.004" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0 0.1 0"/><mass value="0.3"/>
      <inertia ixx="0.003" iyy="0.0005" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tip">
    <inertial><mass value="0.1"/><inertia ixx="0.0001" iyy="0.0001" izz="0.0001" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.1 0 0.2" rpy="0 0 1.5707963267948966"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2" upper="2" effort="10" velocity="5"/>
    <dynamics damping="0.5"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="link1"/><child link="link2"/><origin xyz="0 0 0.3"/><axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.1" effort="10" velocity="5"/>
  </joint>
  <joint name="j3" type="continuous">
    <parent link="link2"/><child link="link3"/><origin xyz="0.1 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="1 0 0"/>
  </joint>
  <joint name="tip_weld" type="fixed">
    <parent link="link3"/><child link="tip"/><origin xyz="0 0.2 0"/>
  </joint>
</robot>
