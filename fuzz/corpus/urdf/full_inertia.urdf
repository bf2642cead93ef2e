<?xml version="1.0"?>
<robot name="full_inertia">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.05 0.01 -0.02" rpy="0.2 0.1 -0.3"/><mass value="1.5"/>
      <inertia ixx="0.010" ixy="0.002" ixz="-0.001" iyy="0.014" iyz="0.0015" izz="0.016"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.12 0 0.03" rpy="0 0 0"/><mass value="0.6"/>
      <inertia ixx="0.002" ixy="-0.0004" ixz="0.0003" iyy="0.007" iyz="0" izz="0.0075"/></inertial>
  </link>
  <joint name="j1" type="continuous">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
</robot>
