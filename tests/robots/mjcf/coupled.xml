<!-- Refused: an equality constraint coupling two joints (tests/mjcf_input.rs). -->
<mujoco model="coupled">
  <worldbody>
    <body name="l1">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <body name="l2" pos="0.2 0 0">
        <joint name="j2" type="hinge" axis="0 0 1"/>
        <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      </body>
    </body>
  </worldbody>
  <equality><joint joint1="j2" joint2="j1" polycoef="0 1 0 0 0"/></equality>
</mujoco>
