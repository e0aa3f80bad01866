version: 1
name: arm-label-noisy
# Hard because: the detector is label-only (no box: a detection says "it is somewhere in view")
# and noisy (true positive 0.75, a false positive 5% of looks per unseen target), so the agent
# must localize a target from several overlapping views before its Find is correct, and false
# detections pull its belief to empty space. One target may sit inside an open bin, visible
# only from above. A wrist camera on an arm over a 1.6 x 1.6 m table (octree 16 at 0.1 m),
# range 0.1-1.0 m; the arm moves slowly (0.3 m/s) within its workspace box. A Find counts when
# the declared location is within 0.2 m of the target's box (find_tolerance; the default, one
# 0.1 m cell, asks a label-only agent for a precision its detector never gives it).
region: {center: [0.0, 0.0, 0.5], size: [1.6, 1.6, 1.2]}   # z from -0.1 (the table surface at -0.01) to 1.1
robot:
  start: {position: [-0.6, -0.6, 0.8], yaw_deg: 45, pitch_deg: 35}
  camera: {fov_deg: 60, aspect: 1.0, near: 0.1, far: 1.0}
  speed: {linear: 0.3, angular: 1.0}
  reach: {min: [-0.7, -0.7, 0.2], max: [0.7, 0.7, 0.95]}
  base: free
obstacles:
  - {name: table, min: [-0.8, -0.8, -0.1], max: [0.8, 0.8, -0.01]}
  # an open bin (four thin walls) 0.3 x 0.4 x 0.15 m
  - {name: bin_wall1, min: [-0.55, 0.15, 0.0], max: [-0.25, 0.17, 0.15]}
  - {name: bin_wall2, min: [-0.55, 0.53, 0.0], max: [-0.25, 0.55, 0.15]}
  - {name: bin_wall3, min: [-0.55, 0.17, 0.0], max: [-0.53, 0.53, 0.15]}
  - {name: bin_wall4, min: [-0.27, 0.17, 0.0], max: [-0.25, 0.53, 0.15]}
  # a small two-board shelf unit at the +x edge
  - {name: shelf_side1, min: [0.45, -0.6, 0.0], max: [0.75, -0.58, 0.56]}
  - {name: shelf_side2, min: [0.45, -0.02, 0.0], max: [0.75, 0.0, 0.56]}
  - {name: shelf_board, min: [0.45, -0.58, 0.26], max: [0.75, -0.02, 0.28]}
  - {name: shelf_top, min: [0.45, -0.6, 0.54], max: [0.75, 0.0, 0.56]}
  # a tall cereal box and a toolbox
  - {name: cereal_box, min: [0.0, -0.3, 0.0], max: [0.2, -0.23, 0.3]}
  - {name: toolbox, min: [0.1, 0.3, 0.0], max: [0.5, 0.5, 0.18]}
objects:
  - {id: screwdriver, size: [0.12, 0.04, 0.04], place: surface}
  - {id: tape, size: 0.08, place: surface}
detector: {true_positive: 0.75, false_positive: 0.05, boxes: false, occlusion: true}
find_tolerance: 0.2
budget_s: 120
