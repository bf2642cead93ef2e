<?xml version="1.0"?>
<!-- A planar two-link arm in the vertical x-z plane, both joints about y:
     the robot that models/two_link_arm.toml models by hand. Numbers made
     up but physical: link 1 is 0.3 m, 1.2 kg, centre of mass at 0.15 m;
     link 2 is 0.8 kg, centre of mass at 0.1 m from the elbow. -->
<robot name="two_link_arm">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.15 0 0" rpy="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0095" iyz="0" izz="0.0095"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="0.8"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/></inertial>
  </link>
  <joint name="shoulder" type="continuous">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
</robot>
