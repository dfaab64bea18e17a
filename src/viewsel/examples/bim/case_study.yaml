# viewsel scene: Case study (paper §5): three wall frames installed side by side, a faceted wall on an arc about the robot
# Written by src/viewsel/examples/bim/build_samples.py; edit the description there and rebuild.
units: m
description: "Case study (paper §5): three wall frames installed side by side, a faceted wall on an arc about the robot"
objects:
  - name: floor_slab
    layer: as-built
    role: floor
    mesh: meshes/case_study_floor.obj
  - name: wall_north
    layer: as-built
    position: [0, 3.925, 1.5]
    box: {size: [9, 0.15, 3]}
  - name: wall_east
    layer: as-built
    position: [4.425, -0.075, 1.5]
    box: {size: [0.15, 7.85, 3]}
  - name: column_sw
    layer: as-built
    position: [-3, -2.8, 1.5]
    box: {size: [0.3, 0.3, 3]}
  - name: column_ne
    layer: as-built
    position: [3, 2.8, 1.5]
    box: {size: [0.3, 0.3, 3]}
  - name: rack_M1
    layer: as-built
    position: [-0.2, -1.9, 1.32]
    boxes:
      - {size: [1.4, 0.15, 0.1], position: [0, 0, -1.27]}
      - {size: [0.06, 0.06, 1.85], position: [-0.67, -0.0945, -0.395]}
      - {size: [0.06, 0.06, 1.85], position: [0.67, -0.0945, -0.395]}
      - {size: [1.28, 0.06, 0.06], position: [0, -0.0945, 0.5]}
  - name: rack_M2
    layer: as-built
    position: [-1.756389, -1.089795, 1.32]
    rotation: [0.887010802, 0, 0, -0.461748673]
    boxes:
      - {size: [1.4, 0.15, 0.1], position: [0, 0, -1.27]}
      - {size: [0.06, 0.06, 1.85], position: [-0.67, -0.0945, -0.395]}
      - {size: [0.06, 0.06, 1.85], position: [0.67, -0.0945, -0.395]}
      - {size: [1.28, 0.06, 0.06], position: [0, -0.0945, 0.5]}
  - name: rack_M3
    layer: as-built
    position: [1.356389, -1.089795, 1.32]
    rotation: [0.887010802, 0, 0, 0.461748673]
    boxes:
      - {size: [1.4, 0.15, 0.1], position: [0, 0, -1.27]}
      - {size: [0.06, 0.06, 1.85], position: [-0.67, -0.0945, -0.395]}
      - {size: [0.06, 0.06, 1.85], position: [0.67, -0.0945, -0.395]}
      - {size: [1.28, 0.06, 0.06], position: [0, -0.0945, 0.5]}
  - name: M1
    layer: materials
    type: stud_frame
    position: [-0.2, -1.9, 1.32]
    rotation: [1, 0, 0, 0]
    pick_direction: [0, -1, 0]
    offset: 0.0445
    mesh: meshes/stud_frame.obj
  - name: M2
    layer: materials
    type: stud_frame
    position: [-1.756389, -1.089795, 1.32]
    rotation: [0.887010802, 0, 0, -0.461748673]
    pick_direction: [-0.819152121, -0.573576327, 0]
    offset: 0.0445
    mesh: meshes/stud_frame.obj
  - name: M3
    layer: materials
    type: stud_frame
    position: [1.356389, -1.089795, 1.32]
    rotation: [0.887010802, 0, 0, 0.461748673]
    pick_direction: [0.819152121, -0.573576327, 0]
    offset: 0.0445
    mesh: meshes/stud_frame.obj
  - name: T1
    layer: targets
    type: stud_frame
    position: [-1.324271, 1.53167, 1.2]
    normal: [0.591721721, -0.806142298, 0]
    order: 1
    mesh: meshes/stud_frame.obj
  - name: T2
    layer: targets
    type: stud_frame
    position: [-0.2, 1.9, 1.2]
    normal: [0, -1, 0]
    order: 2
    mesh: meshes/stud_frame.obj
  - name: T3
    layer: targets
    type: stud_frame
    position: [0.924271, 1.53167, 1.2]
    normal: [-0.591721721, -0.806142298, 0]
    order: 3
    mesh: meshes/stud_frame.obj
