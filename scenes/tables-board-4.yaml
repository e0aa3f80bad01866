version: 1
name: tables-board-4
# Hard because: four targets, and a 2.0 m board splits the room from the -y wall to y = 1.0,
# so the two halves see nothing of each other and a camera must travel around the board's end
# (a 0.6 m gap at the +y wall) to change sides: a straight line through the board is not a path.
# Two tables (one per half, targets may be under them), a low cabinet; targets rest on a
# surface (table tops, cabinet top, floor), 0.126 m cubes. Free-flying camera, occlusion-aware
# detector, true positive 0.9; 3.2 x 3.2 x 2.4 m, octree 32 at 0.1 m.
region: {center: [0.0, 0.0, 1.1], size: [3.2, 3.2, 2.4]}   # z from -0.1 to 2.3
robot:
  start: {position: [-1.2, -1.1, 1.2], yaw_deg: 30, pitch_deg: 25}
  camera: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0}
  speed: {linear: 1.0, angular: 0.87}
  reach: {min: [-1.5, -1.5, 0.25], max: [1.5, 1.5, 1.9]}
obstacles:
  - {name: floor, min: [-1.6, -1.6, -0.1], max: [1.6, 1.6, -0.01]}
  - {name: board, min: [-0.03, -1.6, 0.0], max: [0.03, 1.0, 2.0]}
  # table A (x < 0): top 1.0 x 1.0 m at 0.72-0.76 m on four legs
  - {name: table_a_top, min: [-1.3, -0.2, 0.72], max: [-0.3, 0.8, 0.76]}
  - {name: table_a_leg1, min: [-1.3, -0.2, 0.0], max: [-1.25, -0.15, 0.72]}
  - {name: table_a_leg2, min: [-0.35, -0.2, 0.0], max: [-0.3, -0.15, 0.72]}
  - {name: table_a_leg3, min: [-1.3, 0.75, 0.0], max: [-1.25, 0.8, 0.72]}
  - {name: table_a_leg4, min: [-0.35, 0.75, 0.0], max: [-0.3, 0.8, 0.72]}
  # table B (x > 0)
  - {name: table_b_top, min: [0.4, -0.6, 0.72], max: [1.4, 0.4, 0.76]}
  - {name: table_b_leg1, min: [0.4, -0.6, 0.0], max: [0.45, -0.55, 0.72]}
  - {name: table_b_leg2, min: [1.35, -0.6, 0.0], max: [1.4, -0.55, 0.72]}
  - {name: table_b_leg3, min: [0.4, 0.35, 0.0], max: [0.45, 0.4, 0.72]}
  - {name: table_b_leg4, min: [1.35, 0.35, 0.0], max: [1.4, 0.4, 0.72]}
  # a low closed cabinet in the -x half, against the -y wall
  - {name: cabinet, min: [-1.5, -1.6, 0.0], max: [-0.5, -1.2, 0.86]}
objects:
  - {id: cup, size: 0.126, place: surface}
  - {id: toy, size: 0.126, place: surface}
  - {id: book, size: 0.126, place: surface}
  - {id: ball, size: 0.126, place: surface}
detector: {true_positive: 0.9, false_positive: 0.0, boxes: true, occlusion: true}
budget_s: 180
