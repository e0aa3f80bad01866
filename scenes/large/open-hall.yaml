version: 1
name: open-hall
# An open 22 x 16 m hall (hierarchical search: about 35 local 3.2 m regions of floor): eight
# 0.6 m pillars, a reception desk, two rows of benches, four cafe tables on legs and a stage. Two
# 0.12 m targets (trial k uses entry k mod 4): on or under a cafe table, under a bench, on the
# stage, on the desk, on the open floor in a far corner.
# Hard because: the hall is large (352 m^2) against a 3 m camera, so most of it is out of view at
# any time and the belief stays flat until something is seen; pillars and benches hide the floor
# behind them; the start is in one corner and a target can be 25 m away; the detector misses 10%.
region: {center: [0.0, 0.0, 0.95], size: [22.0, 16.0, 2.0]}   # z from -0.05 to 1.95
robot:
  start: {position: [-10.0, -7.0, 1.0], yaw_deg: 35, pitch_deg: 15}
  camera: {fov_deg: 60, aspect: 1.33, near: 0.2, far: 3.0}
  speed: {linear: 1.0, angular: 0.87}
  reach: {min: [-10.9, -7.9, 0.4], max: [10.9, 7.9, 1.5]}
  base: {type: mobile, radius: 0.25, height: 0.5}
  clearance: 0.05
  path_res: 0.1
obstacles:
  - {name: floor, min: [-11.0, -8.0, -0.1], max: [11.0, 8.0, -0.01]}
  - {name: wall-south, min: [-11.0, -8.1, 0.0], max: [11.0, -8.0, 1.9]}
  - {name: wall-north, min: [-11.0, 8.0, 0.0], max: [11.0, 8.1, 1.9]}
  - {name: wall-west, min: [-11.1, -8.0, 0.0], max: [-11.0, 8.0, 1.9]}
  - {name: wall-east, min: [11.0, -8.0, 0.0], max: [11.1, 8.0, 1.9]}
  - {name: pillar-1, min: [-6.3, -3.3, 0.0], max: [-5.7, -2.7, 1.9]}
  - {name: pillar-2, min: [-0.3, -3.3, 0.0], max: [0.3, -2.7, 1.9]}
  - {name: pillar-3, min: [5.7, -3.3, 0.0], max: [6.3, -2.7, 1.9]}
  - {name: pillar-4, min: [-6.3, 2.7, 0.0], max: [-5.7, 3.3, 1.9]}
  - {name: pillar-5, min: [-0.3, 2.7, 0.0], max: [0.3, 3.3, 1.9]}
  - {name: pillar-6, min: [5.7, 2.7, 0.0], max: [6.3, 3.3, 1.9]}
  - {name: pillar-7, min: [-9.3, -0.3, 0.0], max: [-8.7, 0.3, 1.9]}
  - {name: pillar-8, min: [8.7, -0.3, 0.0], max: [9.3, 0.3, 1.9]}
  - {name: desk, min: [-2.0, -7.5, 0.0], max: [2.0, -6.8, 1.0]}
  - {name: bench-1, min: [-4.0, 5.0, 0.3], max: [-1.0, 5.4, 0.45]}
  - {name: bench-1-leg1, min: [-4.0, 5.0, 0.0], max: [-3.9, 5.4, 0.3]}
  - {name: bench-1-leg2, min: [-1.1, 5.0, 0.0], max: [-1.0, 5.4, 0.3]}
  - {name: bench-2, min: [1.0, 5.0, 0.3], max: [4.0, 5.4, 0.45]}
  - {name: bench-2-leg1, min: [1.0, 5.0, 0.0], max: [1.1, 5.4, 0.3]}
  - {name: bench-2-leg2, min: [3.9, 5.0, 0.0], max: [4.0, 5.4, 0.3]}
  - {name: cafe-1-top, min: [7.0, -6.5, 0.72], max: [7.8, -5.7, 0.76]}
  - {name: cafe-1-post, min: [7.35, -6.15, 0.0], max: [7.45, -6.05, 0.72]}
  - {name: cafe-2-top, min: [9.0, -6.5, 0.72], max: [9.8, -5.7, 0.76]}
  - {name: cafe-2-post, min: [9.35, -6.15, 0.0], max: [9.45, -6.05, 0.72]}
  - {name: cafe-3-top, min: [7.0, -4.5, 0.72], max: [7.8, -3.7, 0.76]}
  - {name: cafe-3-post, min: [7.35, -4.15, 0.0], max: [7.45, -4.05, 0.72]}
  - {name: cafe-4-top, min: [9.0, -4.5, 0.72], max: [9.8, -3.7, 0.76]}
  - {name: cafe-4-post, min: [9.35, -4.15, 0.0], max: [9.45, -4.05, 0.72]}
  - {name: stage, min: [-10.0, 5.0, 0.0], max: [-7.0, 7.9, 0.4]}
objects:
  - id: cup
    size: 0.12
    # on cafe table 2, on the desk, on the stage, under cafe table 3
    positions: [[9.4, -6.3, 0.82], [1.0, -7.1, 1.06], [-8.5, 6.5, 0.46], [7.6, -4.3, 0.06]]
  - id: toy
    size: 0.12
    # under bench 2, the far north-east corner, under bench 1, behind pillar 6
    positions: [[2.5, 5.2, 0.06], [10.5, 7.5, 0.06], [-2.5, 5.2, 0.06], [6.0, 3.6, 0.06]]
detector: {true_positive: 0.9, false_positive: 0.0, boxes: true, occlusion: true}
find_tolerance: 0.1
budget_s: 600
