<?xml version="1.0"?>
<!-- zoo.xml (MJCF) and zoo.sdf describe the same robot; spherical and universal are redham joint types. -->
<robot name="zoo">
  <link name="world"/>
  <link name="link1">
    <inertial><origin xyz="0.01 0 -0.2"/><mass value="1"/>
      <inertia ixx="0.02" iyy="0.021" izz="0.004" ixy="0.001" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0 0.05 -0.2"/><mass value="0.7"/>
      <inertia ixx="0.01" iyy="0.012" izz="0.003" ixy="0" ixz="0.0002" iyz="0"/></inertial>
  </link>
  <joint name="ball" type="spherical"><parent link="world"/><child link="link1"/><origin xyz="0 0 1"/></joint>
  <joint name="u" type="universal"><parent link="link1"/><child link="link2"/><origin xyz="0 0 -0.4"/></joint>
</robot>
