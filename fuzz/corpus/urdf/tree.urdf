<?xml version="1.0"?>
<robot name="tree">
  <link name="base"/>
  <link name="wrist">
    <inertial><origin xyz="0 0 0.03" rpy="0 0 0"/><mass value="0.8"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial>
  </link>
  <link name="finger_a">
    <inertial><origin xyz="0 0 0.04" rpy="0 0 0"/><mass value="0.1"/>
      <inertia ixx="0.00006" ixy="0" ixz="0" iyy="0.00006" iyz="0" izz="0.00001"/></inertial>
  </link>
  <link name="finger_b">
    <inertial><origin xyz="0 0 0.04" rpy="0 0 0"/><mass value="0.12"/>
      <inertia ixx="0.00007" ixy="0" ixz="0" iyy="0.00007" iyz="0" izz="0.000012"/></inertial>
  </link>
  <joint name="wrist_roll" type="continuous">
    <parent link="base"/><child link="wrist"/>
    <origin xyz="0 0 0.2" rpy="0 0.6 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="finger_a_joint" type="revolute">
    <parent link="wrist"/><child link="finger_a"/>
    <origin xyz="0.02 0 0.06" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="5" velocity="4"/>
  </joint>
  <joint name="finger_b_joint" type="revolute">
    <parent link="wrist"/><child link="finger_b"/>
    <origin xyz="-0.02 0 0.06" rpy="0 0 3.141592653589793"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="5" velocity="4"/>
  </joint>
</robot>
