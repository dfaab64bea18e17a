<?xml version="1.0"?>
<!--
  KUKA KR60-3 on a tracked base, with a flat wall-frame gripper on tool0.
  Written for viewsel from the figures in docs/robots.md (box and cylinder geometry).
  Frames: base_footprint on the floor at the tracked base's footprint centre,
  +x forward; base_link is the arm base (A1 axis), 0.2 m behind the centre on
  a 0.2 m pedestal on top of the 0.6 m body. Joint origins and limits are
  KUKA's; at zero pose the arm points along +x, flange at (2.19, 0, 0.96) in
  base_link. gripper_tcp is the gripper's contact point, its +z the approach
  direction (tool0's +z, 0.15 m out from the flange).
  docs/robots.md gives the collision boxes' sizes and, for some, where they sit;
  the others are placed here: link_1 about the A1 axis under the shoulder;
  link_3 (the A3 gear housing with the wrist motors behind it) from 0.35 m
  behind the elbow to just short of A4, from 0.2 m below the A3 axis to
  0.33 m above it (the forearm axis is 0.145 m above);
  link_4 to link_6 along the wrist.
  Every link's inertial frame is its link frame, so PyBullet's link state and
  the URDF link frame coincide.
-->
<robot name="kr60_3_tracked">
  <!-- ============================================================ tracked base -->
  <link name="base_footprint">
    <inertial><origin xyz="0 0 0"/><mass value="1500"/><inertia ixx="100" ixy="0" ixz="0" iyy="100" iyz="0" izz="100"/></inertial>
    <visual><origin xyz="0 0 0.45"/><geometry><box size="1.5 0.70 0.30"/></geometry></visual>
    <collision><origin xyz="0 0 0.45"/><geometry><box size="1.5 0.70 0.30"/></geometry></collision>
  </link>
  <joint name="track_left_joint" type="fixed">
    <parent link="base_footprint"/><child link="track_left"/><origin xyz="0 0.46 0.20" rpy="0 0 0"/>
  </joint>
  <link name="track_left">
    <inertial><origin xyz="0 0 0"/><mass value="300"/><inertia ixx="10" ixy="0" ixz="0" iyy="10" iyz="0" izz="10"/></inertial>
    <visual><geometry><box size="1.8 0.28 0.40"/></geometry></visual>
    <collision><geometry><box size="1.8 0.28 0.40"/></geometry></collision>
  </link>
  <joint name="track_right_joint" type="fixed">
    <parent link="base_footprint"/><child link="track_right"/><origin xyz="0 -0.46 0.20" rpy="0 0 0"/>
  </joint>
  <link name="track_right">
    <inertial><origin xyz="0 0 0"/><mass value="300"/><inertia ixx="10" ixy="0" ixz="0" iyy="10" iyz="0" izz="10"/></inertial>
    <visual><geometry><box size="1.8 0.28 0.40"/></geometry></visual>
    <collision><geometry><box size="1.8 0.28 0.40"/></geometry></collision>
  </link>
  <joint name="pedestal_joint" type="fixed">
    <parent link="base_footprint"/><child link="pedestal"/><origin xyz="-0.2 0 0.60" rpy="0 0 0"/>
  </joint>
  <link name="pedestal">
    <inertial><origin xyz="0 0 0"/><mass value="100"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><origin xyz="0 0 0.10"/><geometry><cylinder radius="0.30" length="0.20"/></geometry></visual>
    <collision><origin xyz="0 0 0.10"/><geometry><cylinder radius="0.30" length="0.20"/></geometry></collision>
  </link>
  <joint name="arm_mount_joint" type="fixed">
    <parent link="pedestal"/><child link="base_link"/><origin xyz="0 0 0.20" rpy="0 0 0"/>
  </joint>
  <!-- ============================================================ KR60-3 -->
  <link name="base_link">
    <inertial><origin xyz="0 0 0"/><mass value="200"/><inertia ixx="5" ixy="0" ixz="0" iyy="5" iyz="0" izz="5"/></inertial>
    <visual><origin xyz="-0.08 0 0.425"/><geometry><box size="0.80 0.63 0.85"/></geometry></visual>
    <collision><origin xyz="-0.08 0 0.425"/><geometry><box size="0.80 0.63 0.85"/></geometry></collision>
  </link>
  <joint name="a1" type="revolute">
    <parent link="base_link"/><child link="link_1"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-3.228859" upper="3.228859" effort="10000" velocity="2.234021"/>
  </joint>
  <link name="link_1">
    <inertial><origin xyz="0 0 0"/><mass value="150"/><inertia ixx="5" ixy="0" ixz="0" iyy="5" iyz="0" izz="5"/></inertial>
    <visual><origin xyz="0.15 0 0.735"/><geometry><box size="0.84 1.13 0.51"/></geometry></visual>
    <collision><origin xyz="0.15 0 0.735"/><geometry><box size="0.84 1.13 0.51"/></geometry></collision>
  </link>
  <joint name="a2" type="revolute">
    <parent link="link_1"/><child link="link_2"/><origin xyz="0.35 0 0.815" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.356194" upper="0.610865" effort="10000" velocity="1.780236"/>
  </joint>
  <link name="link_2">
    <inertial><origin xyz="0 0 0"/><mass value="100"/><inertia ixx="5" ixy="0" ixz="0" iyy="5" iyz="0" izz="5"/></inertial>
    <visual><origin xyz="0.41 -0.30 0"/><geometry><box size="1.17 0.42 0.39"/></geometry></visual>
    <collision><origin xyz="0.41 -0.30 0"/><geometry><box size="1.17 0.42 0.39"/></geometry></collision>
  </link>
  <joint name="a3" type="revolute">
    <parent link="link_2"/><child link="link_3"/><origin xyz="0.85 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.757620" effort="10000" velocity="2.234021"/>
  </joint>
  <link name="link_3">
    <inertial><origin xyz="0 0 0"/><mass value="80"/><inertia ixx="3" ixy="0" ixz="0" iyy="3" iyz="0" izz="3"/></inertial>
    <visual><origin xyz="0.065 -0.095 0.065"/><geometry><box size="0.83 0.81 0.53"/></geometry></visual>
    <collision><origin xyz="0.065 -0.095 0.065"/><geometry><box size="0.83 0.81 0.53"/></geometry></collision>
  </link>
  <joint name="a4" type="revolute">
    <parent link="link_3"/><child link="link_4"/><origin xyz="0.465 0 0.145" rpy="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="-6.108652" upper="6.108652" effort="10000" velocity="4.537856"/>
  </joint>
  <link name="link_4">
    <inertial><origin xyz="0 0 0"/><mass value="30"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><origin xyz="0.135 0 0"/><geometry><box size="0.47 0.25 0.19"/></geometry></visual>
    <collision><origin xyz="0.135 0 0"/><geometry><box size="0.47 0.25 0.19"/></geometry></collision>
  </link>
  <joint name="a5" type="revolute">
    <parent link="link_4"/><child link="link_5"/><origin xyz="0.355 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.076942" upper="2.076942" effort="10000" velocity="4.276057"/>
  </joint>
  <link name="link_5">
    <inertial><origin xyz="0 0 0"/><mass value="15"/><inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/></inertial>
    <visual><origin xyz="0.05 0 0"/><geometry><box size="0.22 0.18 0.16"/></geometry></visual>
    <collision><origin xyz="0.05 0 0"/><geometry><box size="0.22 0.18 0.16"/></geometry></collision>
  </link>
  <joint name="a6" type="revolute">
    <parent link="link_5"/><child link="link_6"/><origin xyz="0.17 0 0" rpy="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="-6.108652" upper="6.108652" effort="10000" velocity="5.619960"/>
  </joint>
  <link name="link_6">
    <inertial><origin xyz="0 0 0"/><mass value="2"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    <visual><origin xyz="-0.02 0 0"/><geometry><box size="0.04 0.135 0.135"/></geometry></visual>
    <collision><origin xyz="-0.02 0 0"/><geometry><box size="0.04 0.135 0.135"/></geometry></collision>
  </link>
  <joint name="tool0_joint" type="fixed">
    <parent link="link_6"/><child link="tool0"/><origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <link name="tool0">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
  <!-- ============================================================ wall-frame gripper -->
  <joint name="gripper_joint" type="fixed">
    <parent link="tool0"/><child link="gripper"/><origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="gripper">
    <inertial><origin xyz="0 0 0"/><mass value="25"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><origin xyz="0 0 0.075"/><geometry><box size="0.60 0.40 0.15"/></geometry></visual>
    <collision><origin xyz="0 0 0.075"/><geometry><box size="0.60 0.40 0.15"/></geometry></collision>
  </link>
  <joint name="gripper_tcp_joint" type="fixed">
    <parent link="gripper"/><child link="gripper_tcp"/><origin xyz="0 0 0.15" rpy="0 0 0"/>
  </joint>
  <link name="gripper_tcp">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
</robot>
