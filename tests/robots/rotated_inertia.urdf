<?xml version="1.0"?>
<!-- One link on a vertical hinge, its inertial frame rotated 90 degrees
     about x: principal moments (1.5, 2, 1) kg m^2 about the frame's axes,
     so the hinge (world z, the frame's y after the rotation) sees 2.0 and
     M(q) = 2.0 at every q. An importer that drops the rotation gives 1.0
     (MuJoCo issue 3559, 3.12.0). tests/mujoco_versions.rs. -->
<robot name="rotated_inertia">
  <link name="base"/>
  <link name="body">
    <inertial><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><mass value="1.0"/>
      <inertia ixx="1.5" ixy="0" ixz="0" iyy="2.0" iyz="0" izz="1.0"/></inertial>
  </link>
  <joint name="hinge" type="continuous">
    <parent link="base"/><child link="body"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
</robot>
