<?xml version="1.0"?>
<!-- Mimic joints of every shape armbond reads: `elbow` follows its own
     ancestor `shoulder` (multiplier -0.5, offset 0.2: the columns of a
     leader and a follower on one path add), `tip` follows `elbow` (a chain
     of mimics, resolved to q_tip = -q_shoulder + 0.3), and `finger_r`
     follows its sibling `finger_l` (a gripper). `elbow` has damping and
     Coulomb friction of its own; its limits narrow the shoulder's range to
     [-1.4, 1.4]. -->
<robot name="mimic">
  <link name="base"/>
  <link name="upper">
    <inertial><origin xyz="0.15 0 0" rpy="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="lower">
    <inertial><origin xyz="0.1 0.01 0" rpy="0 0 0.3"/><mass value="0.6"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.0045"/></inertial>
  </link>
  <link name="tip">
    <inertial><origin xyz="0.04 0 0" rpy="0 0 0"/><mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/></inertial>
  </link>
  <link name="finger_l">
    <inertial><origin xyz="0 0.01 0" rpy="0 0 0"/><mass value="0.05"/>
      <inertia ixx="2e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="2e-5"/></inertial>
  </link>
  <link name="finger_r">
    <inertial><origin xyz="0 -0.01 0" rpy="0 0 0"/><mass value="0.05"/>
      <inertia ixx="2e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="2e-5"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="80" velocity="2"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="lower"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="0.9" effort="40" velocity="2"/>
    <dynamics damping="0.05" friction="0.02"/>
    <mimic joint="shoulder" multiplier="-0.5" offset="0.2"/>
  </joint>
  <joint name="tip" type="revolute">
    <parent link="lower"/><child link="tip"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="10" velocity="4"/>
    <mimic joint="elbow" multiplier="2" offset="-0.1"/>
  </joint>
  <joint name="finger_l" type="prismatic">
    <parent link="lower"/><child link="finger_l"/>
    <origin xyz="0.2 0.02 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <joint name="finger_r" type="prismatic">
    <parent link="lower"/><child link="finger_r"/>
    <origin xyz="0.2 -0.02 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
    <mimic joint="finger_l"/>
  </joint>
</robot>
