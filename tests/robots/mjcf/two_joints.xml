<!-- Refused: a body with two joints (tests/mjcf_input.rs). -->
<mujoco model="two_joints">
  <worldbody>
    <body name="wrist">
      <joint name="a" type="hinge" axis="0 0 1"/>
      <joint name="b" type="hinge" axis="0 1 0"/>
      <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
    </body>
  </worldbody>
</mujoco>
