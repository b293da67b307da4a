<!-- arm3 in MJCF; arm3.urdf and arm3.sdf describe the same robot (tests/test_robot_formats.py).
     The base has no joint: it is the robot's base, mounted as validate's base option says. -->
<mujoco model="arm3">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <inertial pos="0.01 -0.02 0.03" mass="2" fullinertia="0.05 0.06 0.07 0.001 -0.002 0.003"/>
      <body name="link1" pos="0.1 0 0.2" quat="0.7071067811865476 0 0 0.7071067811865476">
        <joint name="j1" type="hinge" axis="0 0.6 0.8" damping="0.5" armature="0.01" range="-2 2" limited="true"/>
        <inertial pos="0 0 0.15" mass="1" fullinertia="0.02 0.021 0.005 0 0.0005 0"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="j2" type="slide" axis="1 0 0" range="-0.1 0.1" limited="true"/>
          <inertial pos="0.05 0 0" mass="0.5" fullinertia="0.001 0.004 0.004 0 0 0"/>
          <body name="link3" pos="0.1 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
            <joint name="j3" type="hinge" axis="1 0 0"/>
            <inertial pos="0 0.1 0" mass="0.3" fullinertia="0.003 0.0005 0.003 0 0 0"/>
            <body name="tip" pos="0 0.2 0">
              <inertial pos="0 0 0" mass="0.1" diaginertia="0.0001 0.0001 0.0001"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="j1"/></actuator>
</mujoco>
