<!-- A ball joint from the world, then two hinges in one body (a universal joint: x, then y).
     zoo.urdf and zoo.sdf describe the same robot (tests/test_robot_formats.py). -->
<mujoco model="zoo">
  <worldbody>
    <body name="link1" pos="0 0 1">
      <joint name="ball" type="ball"/>
      <inertial pos="0.01 0 -0.2" mass="1" fullinertia="0.02 0.021 0.004 0.001 0 0"/>
      <body name="link2" pos="0 0 -0.4">
        <joint name="u1" type="hinge" axis="1 0 0"/>
        <joint name="u2" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0.05 -0.2" mass="0.7" fullinertia="0.01 0.012 0.003 0 0.0002 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
