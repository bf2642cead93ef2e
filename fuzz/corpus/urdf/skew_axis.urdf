<?xml version="1.0"?>
<robot name="skew_axis">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.05 0.05 0" rpy="0 0 0"/><mass value="0.9"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.005"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/></inertial>
  </link>
  <joint name="j1" type="continuous">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0.3 -0.5 0.8"/>
  </joint>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0.1 0" rpy="0 0 0"/><axis xyz="1 1 0"/>
  </joint>
</robot>
