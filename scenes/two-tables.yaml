version: 1
name: two-tables
# The thesis-like simulation setting (chapter "GenMOS", "Evaluation in Simulation"):
# a 3.2 x 3.2 x 2.4 m region (10.2 m^2 x 2.4 m), two tables separated by a board, a shelf;
# two 0.126 m cubes (0.002 m^3) placed on a surface (table top, shelf board or floor,
# also under the tables) at random from each trial's seed. Surface heights (floor -0.01,
# tables 0.76, shelf 0.05 / 0.47 / 0.97 / 1.47) sit in the upper part of a 0.1 m voxel layer,
# so that a cube resting on one has its center in the free layer above it.
# Hard because: the board hides each table's side from the other, targets under a table are
# seen only from low viewpoints, and the detector misses a visible target one look in ten.
region: {center: [0.0, 0.0, 1.1], size: [3.2, 3.2, 2.4]}   # z from -0.1 (one 0.1 m layer below the floor) to 2.3
robot:
  start: {position: [-1.3, 0.0, 1.2], yaw_deg: 0, pitch_deg: 20}
  camera: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0}
  speed: {linear: 1.0, angular: 0.87}
  reach: {min: [-1.5, -1.5, 0.25], max: [1.5, 1.5, 1.9]}
obstacles:
  - {name: floor, min: [-1.6, -1.6, -0.1], max: [1.6, 1.6, -0.01]}
  # table A (y < 0): top 1.2 x 0.8 m at 0.72-0.76 m, four legs
  - {name: table_a_top, min: [-1.0, -1.3, 0.72], max: [0.2, -0.5, 0.76]}
  - {name: table_a_leg1, min: [-1.0, -1.3, 0.0], max: [-0.95, -1.25, 0.72]}
  - {name: table_a_leg2, min: [0.15, -1.3, 0.0], max: [0.2, -1.25, 0.72]}
  - {name: table_a_leg3, min: [-1.0, -0.55, 0.0], max: [-0.95, -0.5, 0.72]}
  - {name: table_a_leg4, min: [0.15, -0.55, 0.0], max: [0.2, -0.5, 0.72]}
  # table B (y > 0): top 1.2 x 0.8 m at 0.72-0.76 m, four legs
  - {name: table_b_top, min: [-0.4, 0.5, 0.72], max: [0.8, 1.3, 0.76]}
  - {name: table_b_leg1, min: [-0.4, 0.5, 0.0], max: [-0.35, 0.55, 0.72]}
  - {name: table_b_leg2, min: [0.75, 0.5, 0.0], max: [0.8, 0.55, 0.72]}
  - {name: table_b_leg3, min: [-0.4, 1.25, 0.0], max: [-0.35, 1.3, 0.72]}
  - {name: table_b_leg4, min: [0.75, 1.25, 0.0], max: [0.8, 1.3, 0.72]}
  # the separating board between the tables: blocks views from one side to the other
  - {name: board, min: [-0.7, -0.03, 0.0], max: [0.9, 0.03, 1.4]}
  # a shelf against the +x wall: two sides, a back, three boards and a top
  - {name: shelf_side1, min: [1.2, -1.3, 0.0], max: [1.55, -1.28, 1.47]}
  - {name: shelf_side2, min: [1.2, -0.52, 0.0], max: [1.55, -0.5, 1.47]}
  - {name: shelf_back, min: [1.53, -1.28, 0.0], max: [1.55, -0.52, 1.47]}
  - {name: shelf_board1, min: [1.2, -1.28, 0.0], max: [1.53, -0.52, 0.05]}
  - {name: shelf_board2, min: [1.2, -1.28, 0.45], max: [1.53, -0.52, 0.47]}
  - {name: shelf_board3, min: [1.2, -1.28, 0.95], max: [1.53, -0.52, 0.97]}
  - {name: shelf_top, min: [1.2, -1.3, 1.45], max: [1.55, -0.5, 1.47]}
objects:
  - {id: cup, size: 0.126, place: surface}
  - {id: toy, size: 0.126, place: surface}
# An occlusion-aware detector that misses a visible target one look in ten: the GenMOS
# setting (volumetric observations with occlusion); the thesis' original simulation ignored
# occlusion (see lab121's scene.yaml for that setting).
detector: {true_positive: 0.9, false_positive: 0.0, boxes: true, occlusion: true}
budget_s: 180
