<?xml version="1.0"?>
<robot name="prismatic">
  <link name="base"/>
  <link name="carriage">
    <inertial><origin xyz="0	1 0.05" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.008"/></inertial>
  </link>
  <link name="arm">
    <inertial><origin xyz="0.15 0 0" rpy="0 0 0"/><mass value="0.8"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.006"/></inertial>
  </link>
  <joint name="lift" type="prismatic">
    <parent link="base"/><child link="carriage"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>\axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="0.4" effort="200" velocity="0.5"/>
  </joint>
  <joint name="swing" type="revolute">
    <parent link="carriage"/><child link="arm"/>
    <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
</robot>
