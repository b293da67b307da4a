<!-- A hinge with a non-zero ref (MuJoCo's qpos0) under a slide: redham's q is still MuJoCo's qpos. -->
<mujoco model="ref_hinge">
  <worldbody>
    <body name="carriage" pos="0 0 0.5">
      <joint name="rail" type="slide" axis="1 0 0" ref="0.2"/>
      <geom type="box" size="0.1 0.05 0.05" density="500"/>
      <body name="arm" pos="0.1 0 0">
        <joint name="pivot" type="hinge" axis="0 1 0" ref="0.7"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.03"/>
      </body>
    </body>
  </worldbody>
</mujoco>
