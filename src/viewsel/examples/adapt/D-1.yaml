# viewsel run config: D-1, the case study with a worker crossing T1's place (adaptation, docs/adapt.md).
# A worker walks from rack M3 towards the north wall, between the rack side and the element, during
# states 30-80 of op 02 (T1's place), right through camera 1's view of the element. `viewsel run-all` answers
# the intrusion when it arrives (adapt/ in the op folder); `viewsel adapt --follow` fed the same line agrees.
name: D-1
bim: ../bim/case_study.3dm    # relative to this file
seed: 0
camera:
  sensor: color          # the D435's colour camera's view is the coverage frustum (docs/results.md: "The camera model")
  fov_h_deg: 69.4        # paper Table 2: colour FOV 69.4 x 42.5 deg (the depth camera's is 87 x 58)
  fov_v_deg: 42.5        # paper Table 2
  near: 0.28             # D435 min-Z at 1280 x 720 (docs/robots.md)
  far: 10.0              # paper Table 2: maximum depth range 10 m
robots:
  construction:
    urdf: kr60_3_tracked
    base_position: [0.0, 0.0, 0.0]    # the tracked base's footprint centre, placed with the scene
    base_yaw_deg: 0.0
    home_q_deg: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]   # KUKA home: a2 = -90, a3 = +90
  supervising:
    urdf: turtlebot3_omx_d435
    fleet:                 # paper §5: N = 2 supervising robots; starts on free floor
      - {id: sr1, start: [-2, -3]}
      - {id: sr2, start: [2, 3]}
extract_bim:
  voxel_size: 0.05         # not given in the paper (docs/method.md)
  grid_margin: 1.0
  reach_radius: 3.0
plan:
  approach_distance: 0.3
  object_points: 500       # target points P on the element, not given in the paper (docs/method.md)
sample_poses:
  n_poses: 800             # paper §5: 800 camera poses per motion plan
  alpha_threshold_deg: 40.0  # Eq. 10, not given in the paper: about the half-diagonal FOV (docs/method.md)
filter:
  c_single: 0.5            # paper §5: C_single = 0.5 (Eq. 11)
  c_single_target: 0.4     # paper §5: C_single,target = 0.4 (Eq. 12)
optimize:
  population: 200          # paper §5: NSGA-II population of 200
  generations: 70          # paper §5: 70 generations
  coverage_threshold: 0.97 # paper §5: coverage threshold 0.97
visibility:
  epsilon: 0.10            # Eq. 6, not given in the paper (docs/method.md)
adapt:
  intrusions:
    - kind: person
      id: worker
      op: 02_place_T1
      path: [[2.1, -0.8], [2.0, 0.2], [1.9, 1.4]]   # world metres: from rack M3's east end to the north wall
      radius: 0.25       # half a worker's shoulder width
      height: 1.8
      states: [30, 80]   # walking at constant speed over these states of the op
