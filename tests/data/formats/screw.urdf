<?xml version="1.0"?>
<!-- screw.sdf in URDF: helical is a redham joint type (about Z, pitch 0.1 m/rad). -->
<robot name="screw">
  <link name="world"/>
  <link name="nut">
    <inertial><origin xyz="0.02 0.01 0"/><mass value="0.8"/>
      <inertia ixx="0.004" iyy="0.005" izz="0.006" ixy="0.0001" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="thread" type="helical"><parent link="world"/><child link="nut"/><origin xyz="0 0 0.5"/></joint>
</robot>
