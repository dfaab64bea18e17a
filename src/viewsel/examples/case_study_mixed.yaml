# viewsel run config: the case study (paper §5) with a mixed fleet: two TurtleBots and a drone.
# The drone (built-in quadrotor_d435: a D435 on a pitch gimbal) samples its viewpoints over the whole site
# grid M(E) at 1.5-3.5 m, above the racks and walls where the TurtleBots cannot stand; optimize takes at most
# two TurtleBot cameras and one drone camera per solution, and allocate gives each viewpoint a robot of its
# own model (docs/robot-setup.md: "Mixed fleets"). Keys: `viewsel config-schema`.
name: case_study_mixed
bim: bim/case_study.3dm    # relative to this file
seed: 0
camera:
  sensor: color
  fov_h_deg: 69.4
  fov_v_deg: 42.5
  near: 0.28
  far: 10.0
robots:
  construction:
    urdf: kr60_3_tracked
    base_position: [0.0, 0.0, 0.0]
    base_yaw_deg: 0.0
    home_q_deg: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]
  supervising:
    urdf: turtlebot3_omx_d435          # the fleet's default model
    fleet:
      - {id: sr1, start: [-2, -3]}
      - {id: sr2, start: [2, 3]}
      - {id: uav1, model: quadrotor_d435, start: [-3.5, 3.0]}   # starts landed; its climb counts
    models:
      quadrotor_d435:
        altitude: [1.5, 3.5]           # body centre above the floor, metres (M(E) ends 4 m up)
        body_radius: 0.4               # holds the propellers (0.35 m) and the camera (docs/robots.md)
        envelope_margin: 0.5           # kept from every box of G(s) over the op
        joint_limits_deg: {gimbal_pitch: [-30.0, 90.0]}   # 30 deg up to straight down
        region: off_ground             # only where the TurtleBots cannot stand: over racks, walls, beyond the floor
extract_bim:
  voxel_size: 0.05
  grid_margin: 1.0
  reach_radius: 3.0
plan:
  approach_distance: 0.3
  object_points: 500
sample_poses:
  n_poses: 800             # per model
  alpha_threshold_deg: 40.0
filter:
  c_single: 0.5
  c_single_target: 0.4
optimize:
  population: 200
  generations: 70
  coverage_threshold: 0.97
  objectives: [coverage, distance, travel]   # the robots' total path length from where the last op left them
visibility:
  epsilon: 0.10
simulate:
  drive_frames: 24          # sim/drive.gif: the fleet driving and flying to its viewpoints
