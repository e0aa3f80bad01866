version: 1
name: small-room
# A small fast scene for CI: a 1.6 x 1.6 x 1.2 m region (octree 16 at 0.1 m), one table,
# two 0.1 m cubes at fixed placements (trial k uses entry k mod 3).
# Hard because: it is not - a perfect detector in a small room; it checks that everything runs.
region: {center: [0.0, 0.0, 0.5], size: [1.6, 1.6, 1.2]}   # z from -0.1 to 1.1
robot:
  start: {position: [-0.7, 0.0, 0.9], yaw_deg: 0, pitch_deg: 25}
  camera: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0}
  speed: {linear: 1.0, angular: 0.87}
  reach: {min: [-0.75, -0.75, 0.25], max: [0.75, 0.75, 1.15]}
obstacles:
  - {name: floor, min: [-0.8, -0.8, -0.1], max: [0.8, 0.8, -0.01]}
  - {name: table, min: [-0.25, -0.3, 0.0], max: [0.25, 0.3, 0.47]}
objects:
  - id: cup
    size: 0.1
    positions: [[0.1, 0.15, 0.52], [-0.15, -0.2, 0.52], [0.0, 0.0, 0.52]]
  - id: toy
    size: 0.1
    positions: [[0.55, -0.5, 0.04], [0.5, 0.55, 0.04], [-0.55, 0.6, 0.04]]
detector: {true_positive: 1.0, false_positive: 0.0, boxes: true, occlusion: true}
budget_s: 60
