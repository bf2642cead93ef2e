<!-- Hand-written MJCF for tests/mjcf_input.rs: what armbond maps from
     MuJoCo's compiled model. Joint anchors off the body frame (pos on the
     joints), rotated bodies and inertial frames (quat, euler), a full
     inertia tensor (fullinertia, diagonalised by the compiler), a slide
     joint, a massive welded body (no joint), ranges (limited and not),
     damping, and armature and frictionloss (switched off, with a note).
     Loads in MuJoCo 2.2.2 and 4.1.0. -->
<mujoco model="anchors">
  <compiler angle="radian"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="base" pos="0 0 0.3" quat="0.9238795 0 0 0.3826834">
      <joint name="yaw" type="hinge" axis="0 0 1" pos="0.02 -0.01 0" damping="0.4" armature="0.01" range="-2 2" limited="true"/>
      <inertial pos="0.01 0.02 0.05" mass="2.0" fullinertia="0.02 0.03 0.025 0.001 -0.002 0.0015"/>
      <body name="upper" pos="0.05 0 0.1" euler="1.5707963267948966 0 0.3">
        <joint name="pitch" type="hinge" axis="0 1 0" pos="0 0 -0.03" frictionloss="0.2"/>
        <inertial pos="0.15 0 0" quat="0.9659258 0 0.258819 0" mass="1.2" diaginertia="0.002 0.012 0.011"/>
        <body name="tool" pos="0.3 0 0" quat="0.7071068 0.7071068 0 0">
          <inertial pos="0.02 0 0.01" mass="0.4" diaginertia="0.0004 0.0005 0.0003"/>
          <body name="slider" pos="0.05 0.01 0">
            <joint name="reach" type="slide" axis="1 0.2 0" pos="0.01 0 0" damping="1.5" range="-0.05 0.08" limited="true"/>
            <inertial pos="0.03 0 0" mass="0.3" diaginertia="0.0002 0.0003 0.00025"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
