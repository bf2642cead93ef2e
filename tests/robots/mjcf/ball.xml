<!-- Refused: a ball joint (tests/mjcf_input.rs). -->
<mujoco model="ball">
  <worldbody>
    <body name="shoulder">
      <joint name="socket" type="ball"/>
      <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
    </body>
  </worldbody>
</mujoco>
