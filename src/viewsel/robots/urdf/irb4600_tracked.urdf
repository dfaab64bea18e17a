<?xml version="1.0"?>
<!--
  ABB IRB 4600-60/2.05 on a tracked base, with a flat wall-frame gripper on tool0.
  Written for viewsel from the figures in docs/robots.md (box and cylinder geometry).
  The tracked base, pedestal, gripper and gripper_tcp are the KR60-3's
  (kr60_3_tracked.urdf): base_footprint on the floor at the tracked base's
  footprint centre, +x forward; base_link is the arm's base plate (axis 1),
  0.2 m behind the centre on a 0.2 m pedestal on top of the 0.6 m body.

  Joints (ABB product specification of the IRB 4600, variant 60/2.05):
  - axis ranges: axis 1 +-180, axis 2 -90 .. +150, axis 3 -180 .. +75,
    axis 4 +-400, axis 5 -125 .. +120, axis 6 +-400 degrees;
  - max speeds: 175, 175, 175, 250, 250, 360 deg/s;
  - dimension drawing: axis 2 is 175 mm in front of axis 1 and 495 mm above
    the base plate, upper arm 900 mm (axis 2 to axis 3), elbow offset 175 mm
    (the forearm axis, axis 4, above axis 3 at the zero pose), forearm 960 mm
    (axis 3 to the wrist centre along axis 4), wrist centre to flange 135 mm.
    Reach (wrist centre from axis 1) 0.175 + 0.9 + sqrt(0.96^2 + 0.175^2) = 2.05 m.
  - Zero pose and axis signs are ABB's convention (the same as ROS-Industrial's
    abb_irb4600_support): at q = 0 the upper arm stands vertical and the
    forearm points level along +x; axis 1 turns about +z (counter-clockwise
    seen from above), axes 2, 3 and 5 about +y (positive tips the upper arm
    forward, the forearm and the flange down), axes 4 and 6 about +x (along
    the forearm and the flange normal). At q = 0 the wrist centre is at
    (1.135, 0, 1.57) and the flange at (1.27, 0, 1.57) in base_link.
  Choices made here: joint_1's origin is on the base plate and the 0.495 m
  shoulder height is in joint_2's origin (as the KR60 file writes a2;
  ROS-Industrial puts it into joint_1's, the same kinematics); joint names
  joint_1 .. joint_6 as ROS-Industrial's; tool0 is the flange frame turned
  so its +z is the flange normal (ROS-Industrial's tool0).

  Collision boxes (size in the link frame) are the bounding boxes of
  ROS-Industrial's IRB 4600-60/2.05 collision meshes (abb_irb4600_support),
  link_1's moved down by the 0.495 m joint_1 no longer carries. One choice:
  the forearm mesh (link_4) reaches 0.10 m past axis 5, its fork rounded
  about axis 5; its box stops at axis 5 and the fork's end is in link_5's
  box, the bounding box of a cylinder of the fork's radius (0.098 m) and
  width (0.228 m) about axis 5, which covers it at any axis 5 angle (the
  mesh's whole bounding box would have the gripper touch the forearm from
  26.5 degrees of axis 5 on; with these boxes it does at +-97 degrees).
  Masses and inertias are plausible ones; every link's inertial frame is its
  link frame, so PyBullet's link state and the URDF link frame coincide.
-->
<robot name="irb4600_tracked">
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
  <!-- ============================================================ IRB 4600-60/2.05 -->
  <link name="base_link">
    <inertial><origin xyz="0 0 0"/><mass value="120"/><inertia ixx="5" ixy="0" ixz="0" iyy="5" iyz="0" izz="5"/></inertial>
    <visual><origin xyz="-0.063 0 0.1065"/><geometry><box size="0.676 0.515 0.213"/></geometry></visual>
    <collision><origin xyz="-0.063 0 0.1065"/><geometry><box size="0.676 0.515 0.213"/></geometry></collision>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/><child link="link_1"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.141593" upper="3.141593" effort="10000" velocity="3.054326"/>
  </joint>
  <link name="link_1">
    <inertial><origin xyz="0 0 0"/><mass value="120"/><inertia ixx="5" ixy="0" ixz="0" iyy="5" iyz="0" izz="5"/></inertial>
    <visual><origin xyz="0.0467 0.0489 0.4297"/><geometry><box size="0.621 0.541 0.553"/></geometry></visual>
    <collision><origin xyz="0.0467 0.0489 0.4297"/><geometry><box size="0.621 0.541 0.553"/></geometry></collision>
  </link>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/><child link="link_2"/><origin xyz="0.175 0 0.495" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.570796" upper="2.617994" effort="10000" velocity="3.054326"/>
  </joint>
  <link name="link_2">
    <inertial><origin xyz="0 0 0"/><mass value="60"/><inertia ixx="5" ixy="0" ixz="0" iyy="5" iyz="0" izz="1"/></inertial>
    <visual><origin xyz="0 -0.1836 0.4307"/><geometry><box size="0.280 0.256 1.142"/></geometry></visual>
    <collision><origin xyz="0 -0.1836 0.4307"/><geometry><box size="0.280 0.256 1.142"/></geometry></collision>
  </link>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/><child link="link_3"/><origin xyz="0 0 0.9" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.141593" upper="1.308997" effort="10000" velocity="3.054326"/>
  </joint>
  <link name="link_3">
    <inertial><origin xyz="0 0 0"/><mass value="70"/><inertia ixx="3" ixy="0" ixz="0" iyy="3" iyz="0" izz="3"/></inertial>
    <visual><origin xyz="0.0858 0.0501 0.0947"/><geometry><box size="0.534 0.399 0.475"/></geometry></visual>
    <collision><origin xyz="0.0858 0.0501 0.0947"/><geometry><box size="0.534 0.399 0.475"/></geometry></collision>
  </link>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/><child link="link_4"/><origin xyz="0 0 0.175" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-6.981317" upper="6.981317" effort="10000" velocity="4.363323"/>
  </joint>
  <link name="link_4">
    <inertial><origin xyz="0 0 0"/><mass value="40"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><origin xyz="0.6458 0.003 0"/><geometry><box size="0.628 0.228 0.196"/></geometry></visual>
    <collision><origin xyz="0.6458 0.003 0"/><geometry><box size="0.628 0.228 0.196"/></geometry></collision>
  </link>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/><child link="link_5"/><origin xyz="0.96 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.181662" upper="2.094395" effort="10000" velocity="4.363323"/>
  </joint>
  <link name="link_5">
    <inertial><origin xyz="0 0 0"/><mass value="15"/><inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/></inertial>
    <visual><origin xyz="0 0.003 0"/><geometry><box size="0.196 0.228 0.196"/></geometry></visual>
    <collision><origin xyz="0 0.003 0"/><geometry><box size="0.196 0.228 0.196"/></geometry></collision>
  </link>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/><child link="link_6"/><origin xyz="0.135 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-6.981317" upper="6.981317" effort="10000" velocity="6.283185"/>
  </joint>
  <link name="link_6">
    <inertial><origin xyz="0 0 0"/><mass value="2"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    <visual><origin xyz="-0.035 0 0"/><geometry><box size="0.070 0.125 0.125"/></geometry></visual>
    <collision><origin xyz="-0.035 0 0"/><geometry><box size="0.070 0.125 0.125"/></geometry></collision>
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
