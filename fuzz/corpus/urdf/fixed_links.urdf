<?xml version="1.0"?>
<robot name="fixed_links">
  <link name="world"/>
  <link name="base_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="5"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
  </link>
  <link name="l1">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="0.6"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/></inertial>
  </link>
  <link name="flange"/>
  <link name="tool">
    <inertial><origin xyz="0.03 0.01 0" rpy="0 0 0.4"/><mass value="0.4"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0005"/></inertial>
  </link>
  <joint name="world_fixed" type="fixed">
    <parent link="world"/><child link="base_link"/><origin xyz="0 0 0.3" rpy="0 0 0.5"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="40" velocity="2"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="40" velocity="2"/>
  </joint>
  <joint name="flange_fixed" type="fixed">
    <parent link="l2"/><child link="flange"/><origin xyz="0.2 0 0" rpy="0 0.3 0"/>
  </joint>
  <joint name="tool_fixed" type="fixed">
    <parent link="flange"/><child link="tool"/><origin xyz="0.02 0 0" rpy="0.1 0 0"/>
  </joint>
</robot>
