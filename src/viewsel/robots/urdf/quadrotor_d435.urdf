<?xml version="1.0"?>
<!--
  Supervising drone: an inspection quadrotor of the DJI Matrice 30 / Skydio X10
  class with an Intel RealSense D435 on a pitch gimbal. Written for viewsel
  from the figures in docs/robots.md (box and cylinder geometry); the frame
  size is that class's, the masses and the gimbal's layout are assumed.

  Frames. base_footprint is on the floor directly under the drone, +x forward,
  +z up; it has no collision geometry. The prismatic joint `altitude` (+z)
  carries `body`: its value is the height of the body centre above the floor,
  metres (URDF limits 0.3 ... 8.0; robots.supervising.models.<name>.altitude
  narrows the band at run time). body's collision box, 0.55 x 0.55 x 0.20 m
  centred on its origin, bounds the frame with its propellers and landing
  legs. The gimbal mount hangs under the front of the central box, at
  (0.10, 0, -0.045) in body; the pitch axis is 0.115 below it, at
  (0.10, 0, -0.16) in body, 0.06 below the body's collision box.

  gimbal_pitch turns about the mount's +y (left) axis. POSITIVE pitch tilts the
  optical axis DOWN (a rotation about +y takes +x, forward, towards -z).
  Limits: lower -0.5235988 (30 deg up) ... upper +1.5707963 (90 deg down,
  the optical axis straight at the floor); at 0 the optical axis is level
  along base_footprint's +x.

  The D435 (0.025 x 0.09 x 0.025 m box, 72 g, as in turtlebot3_omx_d435.urdf)
  is held by its back plate, its centre 0.02 in front of the pitch axis:
  camera_link at (0.02, 0, 0) in gimbal_link, i.e. (0.12, 0, h - 0.16) in
  base_footprint at q = [h, 0]. At every pitch in the limits the camera box
  stays at least 0.03 m below the body's box (its highest point is 0.027 above
  the pitch axis, at 30 deg up). camera_optical_frame is OpenCV's camera frame
  at camera_link's origin: +z along the optical axis (camera_link +x), +x right
  (camera_link -y), +y down (camera_link -z).

  Every link's inertial frame is its link frame, so PyBullet's link state and
  the URDF link frame coincide. Materials are for PyBullet renders only.
-->
<robot name="quadrotor_d435">
  <material name="frame_grey"><color rgba="0.25 0.25 0.27 1"/></material>
  <material name="arm_black"><color rgba="0.08 0.08 0.08 1"/></material>
  <material name="prop_grey"><color rgba="0.55 0.55 0.58 0.85"/></material>
  <material name="marker_red"><color rgba="0.85 0.12 0.10 1"/></material>
  <material name="gimbal_black"><color rgba="0.12 0.12 0.12 1"/></material>
  <material name="d435_silver"><color rgba="0.70 0.72 0.75 1"/></material>

  <!-- ============================================================ floor frame and altitude -->
  <link name="base_footprint">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
  <joint name="altitude" type="prismatic">
    <parent link="base_footprint"/><child link="body"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0.3" upper="8.0" effort="100" velocity="2.0"/>
  </joint>

  <!-- ============================================================ airframe -->
  <link name="body">
    <inertial><origin xyz="0 0 0"/><mass value="3.5"/><inertia ixx="0.06" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.10"/></inertial>
    <!-- central box (battery bay, avionics) -->
    <visual><origin xyz="0 0 0"/><geometry><box size="0.20 0.14 0.09"/></geometry><material name="frame_grey"/></visual>
    <!-- GNSS puck on top -->
    <visual><origin xyz="0 0 0.055"/><geometry><cylinder radius="0.03" length="0.02"/></geometry><material name="frame_grey"/></visual>
    <!-- four arms, 0.20 long, from the central box out to the rotors at (+-0.175, +-0.175): 0.495 m wheelbase -->
    <visual><origin xyz="0.1043 0.1043 0.02" rpy="0 0 0.7853981633974483"/><geometry><box size="0.20 0.03 0.025"/></geometry><material name="marker_red"/></visual>
    <visual><origin xyz="-0.1043 0.1043 0.02" rpy="0 0 2.356194490192345"/><geometry><box size="0.20 0.03 0.025"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="-0.1043 -0.1043 0.02" rpy="0 0 -2.356194490192345"/><geometry><box size="0.20 0.03 0.025"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="0.1043 -0.1043 0.02" rpy="0 0 -0.7853981633974483"/><geometry><box size="0.20 0.03 0.025"/></geometry><material name="marker_red"/></visual>
    <!-- motors -->
    <visual><origin xyz="0.175 0.175 0.03"/><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="-0.175 0.175 0.03"/><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="-0.175 -0.175 0.03"/><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="0.175 -0.175 0.03"/><geometry><cylinder radius="0.025" length="0.04"/></geometry><material name="arm_black"/></visual>
    <!-- propeller discs, 0.20 m diameter, reaching +-0.275 -->
    <visual><origin xyz="0.175 0.175 0.055"/><geometry><cylinder radius="0.10" length="0.004"/></geometry><material name="prop_grey"/></visual>
    <visual><origin xyz="-0.175 0.175 0.055"/><geometry><cylinder radius="0.10" length="0.004"/></geometry><material name="prop_grey"/></visual>
    <visual><origin xyz="-0.175 -0.175 0.055"/><geometry><cylinder radius="0.10" length="0.004"/></geometry><material name="prop_grey"/></visual>
    <visual><origin xyz="0.175 -0.175 0.055"/><geometry><cylinder radius="0.10" length="0.004"/></geometry><material name="prop_grey"/></visual>
    <!-- landing legs under the arms, down to z = -0.10 -->
    <visual><origin xyz="0.13 0.13 -0.04625"/><geometry><box size="0.02 0.02 0.1075"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="-0.13 0.13 -0.04625"/><geometry><box size="0.02 0.02 0.1075"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="-0.13 -0.13 -0.04625"/><geometry><box size="0.02 0.02 0.1075"/></geometry><material name="arm_black"/></visual>
    <visual><origin xyz="0.13 -0.13 -0.04625"/><geometry><box size="0.02 0.02 0.1075"/></geometry><material name="arm_black"/></visual>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.55 0.55 0.20"/></geometry></collision>
  </link>

  <!-- ============================================================ pitch gimbal -->
  <joint name="gimbal_mount_joint" type="fixed">
    <parent link="body"/><child link="gimbal_mount"/><origin xyz="0.10 0 -0.045" rpy="0 0 0"/>
  </joint>
  <link name="gimbal_mount">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <!-- damper block and stem under the central box -->
    <visual><origin xyz="0 0 -0.025"/><geometry><box size="0.04 0.04 0.05"/></geometry><material name="gimbal_black"/></visual>
    <!-- yoke: cross bar and two side arms down to the pitch axis, clear of the 0.09 wide camera -->
    <visual><origin xyz="0 0 -0.055"/><geometry><box size="0.02 0.13 0.01"/></geometry><material name="gimbal_black"/></visual>
    <visual><origin xyz="0 0.06 -0.0875"/><geometry><box size="0.02 0.01 0.075"/></geometry><material name="gimbal_black"/></visual>
    <visual><origin xyz="0 -0.06 -0.0875"/><geometry><box size="0.02 0.01 0.075"/></geometry><material name="gimbal_black"/></visual>
    <!-- pitch motor on the left arm, its axis along y -->
    <visual><origin xyz="0 0.075 -0.115" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.02" length="0.02"/></geometry><material name="gimbal_black"/></visual>
    <collision><origin xyz="0 0 -0.025"/><geometry><box size="0.04 0.04 0.05"/></geometry></collision>
  </link>
  <joint name="gimbal_pitch" type="revolute">
    <parent link="gimbal_mount"/><child link="gimbal_link"/><origin xyz="0 0 -0.115" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.5235987755982988" upper="1.5707963267948966" effort="1" velocity="3.0"/>
  </joint>
  <link name="gimbal_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <!-- cradle: back plate between the yoke arms, on the pitch axis -->
    <visual><origin xyz="0.005 0 0"/><geometry><box size="0.005 0.10 0.03"/></geometry><material name="gimbal_black"/></visual>
    <collision><origin xyz="0.005 0 0"/><geometry><box size="0.005 0.10 0.03"/></geometry></collision>
  </link>

  <!-- ============================================================ RealSense D435 on the cradle -->
  <joint name="camera_joint" type="fixed">
    <parent link="gimbal_link"/><child link="camera_link"/><origin xyz="0.02 0 0" rpy="0 0 0"/>
  </joint>
  <link name="camera_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.072"/><inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/></inertial>
    <visual><geometry><box size="0.025 0.09 0.025"/></geometry><material name="d435_silver"/></visual>
    <collision><geometry><box size="0.025 0.09 0.025"/></geometry></collision>
  </link>
  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera_link"/><child link="camera_optical_frame"/><origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <link name="camera_optical_frame">
    <inertial><origin xyz="0 0 0"/><mass value="0.001"/><inertia ixx="0.000001" ixy="0" ixz="0" iyy="0.000001" iyz="0" izz="0.000001"/></inertial>
  </link>
</robot>
