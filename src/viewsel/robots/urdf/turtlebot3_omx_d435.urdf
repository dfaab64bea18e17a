<?xml version="1.0"?>
<!--
  Supervising robot: TurtleBot3 Waffle Pi + OpenManipulator-X + Intel RealSense D435.
  Written for viewsel from the figures in docs/robots.md (box and cylinder geometry).
  base_footprint is on the floor; base_link 0.010 above it. The arm mounts on
  base_link at (-0.092, 0, 0.091); its end effector is at (0.194, 0, 0.3055)
  in base_footprint at zero pose. The D435 sits on link5 at (0.06, 0, 0.05),
  optical axis along link5's +x. camera_optical_frame is OpenCV's camera
  frame: +z along the optical axis (link5 +x), +x right (link5 -y), +y down
  (link5 -z). Wheels are fixed: the base moves as a whole (planar pose), only
  the arm's four joints are joints. Every link's inertial frame is its link
  frame, so PyBullet's link state and the URDF link frame coincide.
-->
<robot name="turtlebot3_omx_d435">
  <!-- ============================================================ TurtleBot3 Waffle Pi -->
  <link name="base_footprint">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
  <joint name="base_joint" type="fixed">
    <parent link="base_footprint"/><child link="base_link"/><origin xyz="0 0 0.010" rpy="0 0 0"/>
  </joint>
  <link name="base_link">
    <inertial><origin xyz="0 0 0"/><mass value="1.4"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="-0.064 0 0.047"/><geometry><box size="0.266 0.266 0.094"/></geometry></visual>
    <collision><origin xyz="-0.064 0 0.047"/><geometry><box size="0.266 0.266 0.094"/></geometry></collision>
  </link>
  <joint name="wheel_left_joint" type="fixed">
    <parent link="base_link"/><child link="wheel_left_link"/><origin xyz="0 0.144 0.023" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="wheel_left_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.03"/><inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/></inertial>
    <visual><geometry><cylinder radius="0.033" length="0.018"/></geometry></visual>
    <collision><geometry><cylinder radius="0.033" length="0.018"/></geometry></collision>
  </link>
  <joint name="wheel_right_joint" type="fixed">
    <parent link="base_link"/><child link="wheel_right_link"/><origin xyz="0 -0.144 0.023" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="wheel_right_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.03"/><inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/></inertial>
    <visual><geometry><cylinder radius="0.033" length="0.018"/></geometry></visual>
    <collision><geometry><cylinder radius="0.033" length="0.018"/></geometry></collision>
  </link>
  <joint name="scan_joint" type="fixed">
    <parent link="base_link"/><child link="base_scan"/><origin xyz="-0.024 0 0.122" rpy="0 0 0"/>
  </joint>
  <link name="base_scan">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><geometry><cylinder radius="0.035" length="0.04"/></geometry></visual>
    <collision><geometry><cylinder radius="0.035" length="0.04"/></geometry></collision>
  </link>
  <!-- ============================================================ OpenManipulator-X -->
  <joint name="arm_mount_joint" type="fixed">
    <parent link="base_link"/><child link="link1"/><origin xyz="-0.092 0 0.091" rpy="0 0 0"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0 0 0"/><mass value="0.08"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0.012 0 0.0085"/><geometry><box size="0.05 0.05 0.017"/></geometry></visual>
    <collision><origin xyz="0.012 0 0.0085"/><geometry><box size="0.05 0.05 0.017"/></geometry></collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.012 0 0.017" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.827433" upper="2.827433" effort="1" velocity="4.8"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><box size="0.036 0.045 0.06"/></geometry></visual>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.036 0.045 0.06"/></geometry></collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0 0 0.0595" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.790708" upper="1.570796" effort="1" velocity="4.8"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="0 0 0"/><mass value="0.14"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0.012 0 0.064"/><geometry><box size="0.05 0.04 0.16"/></geometry></visual>
    <collision><origin xyz="0.012 0 0.064"/><geometry><box size="0.05 0.04 0.16"/></geometry></collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link3"/><child link="link4"/><origin xyz="0.024 0 0.128" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.942478" upper="1.382301" effort="1" velocity="4.8"/>
  </joint>
  <link name="link4">
    <inertial><origin xyz="0 0 0"/><mass value="0.13"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0.062 0 0"/><geometry><box size="0.16 0.04 0.04"/></geometry></visual>
    <collision><origin xyz="0.062 0 0"/><geometry><box size="0.16 0.04 0.04"/></geometry></collision>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link4"/><child link="link5"/><origin xyz="0.124 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.790708" upper="2.042035" effort="1" velocity="4.8"/>
  </joint>
  <link name="link5">
    <inertial><origin xyz="0 0 0"/><mass value="0.14"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0.06 0 0"/><geometry><box size="0.13 0.07 0.05"/></geometry></visual>
    <collision><origin xyz="0.06 0 0"/><geometry><box size="0.13 0.07 0.05"/></geometry></collision>
  </link>
  <joint name="end_effector_joint" type="fixed">
    <parent link="link5"/><child link="end_effector_link"/><origin xyz="0.126 0 0" rpy="0 0 0"/>
  </joint>
  <link name="end_effector_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000001" iyz="0" izz="0.000001"/></inertial>
  </link>
  <!-- ============================================================ RealSense D435 on link5 -->
  <joint name="camera_joint" type="fixed">
    <parent link="link5"/><child link="camera_link"/><origin xyz="0.06 0 0.05" rpy="0 0 0"/>
  </joint>
  <link name="camera_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.072"/><inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/></inertial>
    <visual><geometry><box size="0.025 0.09 0.025"/></geometry></visual>
    <collision><geometry><box size="0.025 0.09 0.025"/></geometry></collision>
  </link>
  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera_link"/><child link="camera_optical_frame"/><origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <link name="camera_optical_frame">
    <inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000001" iyz="0" izz="0.000001"/></inertial>
  </link>
</robot>
