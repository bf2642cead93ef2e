<?xml version="1.0"?>
<robot name="rpy_origin">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.1 0.02 0" rpy="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.011" iyz="0" izz="0.012"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.08 0 0.01" rpy="0 0 0"/><mass value="0.7"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.006"/></inertial>
  </link>
  <joint name="j1" type="continuous">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0.3 -0.2 0.5"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0" rpy="1.1 0.4 -0.7"/><axis xyz="0 0 1"/>
  </joint>
</robot>
