version: 1
name: multi-room
# A 14 x 10 m floor of four 7 x 5 m rooms (hierarchical search: larger than one 3.2 m local octree).
# Walls 1.9 m high with 1 m doorways: the wall x = 0 has doors at y = -2.5 and y = +2.5, the two
# room walls y = 0 have doors at x = -3.5 and x = +3.5, so every room is reached through a door and
# a straight line between rooms is usually blocked. Furniture: tables (legs, tops at 0.72-0.76 m), a sofa, a
# bed, shelves. Two 0.12 m targets in different rooms; across the trials they sit under a table, on
# a table, on a shelf board or on the floor behind the sofa (trial k uses entry k mod 4).
# Hard because: the targets are rooms apart (doorways force long paths around walls), half of the
# placements are hidden (under a table top, behind the sofa's back), the camera reaches 3 m so one
# room needs several viewpoints, and the detector misses 10% of its looks with occlusion on.
region: {center: [0.0, 0.0, 0.95], size: [14.0, 10.0, 2.0]}   # z from -0.05 to 1.95
robot:
  start: {position: [-5.5, -3.5, 1.0], yaw_deg: 30, pitch_deg: 15}
  camera: {fov_deg: 60, aspect: 1.33, near: 0.2, far: 3.0}
  speed: {linear: 0.8, angular: 0.87}
  reach: {min: [-6.9, -4.9, 0.4], max: [6.9, 4.9, 1.5]}
  base: {type: mobile, radius: 0.25, height: 0.5}
  clearance: 0.05
  path_res: 0.1
obstacles:
  - {name: floor, min: [-7.0, -5.0, -0.1], max: [7.0, 5.0, -0.01]}
  - {name: wall-south, min: [-7.0, -5.1, 0.0], max: [7.0, -5.0, 1.9]}
  - {name: wall-north, min: [-7.0, 5.0, 0.0], max: [7.0, 5.1, 1.9]}
  - {name: wall-west, min: [-7.1, -5.0, 0.0], max: [-7.0, 5.0, 1.9]}
  - {name: wall-east, min: [7.0, -5.0, 0.0], max: [7.1, 5.0, 1.9]}
  # the wall x = 0 between the west and east rooms, doors y in [-3, -2] and [2, 3]
  - {name: wall-mid-s, min: [-0.05, -5.0, 0.0], max: [0.05, -3.0, 1.9]}
  - {name: wall-mid-c, min: [-0.05, -2.0, 0.0], max: [0.05, 2.0, 1.9]}
  - {name: wall-mid-n, min: [-0.05, 3.0, 0.0], max: [0.05, 5.0, 1.9]}
  # the walls y = 0 between the south and north rooms, doors x in [-4, -3] and [3, 4]
  - {name: wall-w-1, min: [-7.0, -0.05, 0.0], max: [-4.0, 0.05, 1.9]}
  - {name: wall-w-2, min: [-3.0, -0.05, 0.0], max: [-0.05, 0.05, 1.9]}
  - {name: wall-e-1, min: [0.05, -0.05, 0.0], max: [3.0, 0.05, 1.9]}
  - {name: wall-e-2, min: [4.0, -0.05, 0.0], max: [7.0, 0.05, 1.9]}
  # south-west room: a table on four legs
  - {name: table-sw-top, min: [-5.0, -3.0, 0.72], max: [-3.8, -2.2, 0.76]}
  - {name: table-sw-leg1, min: [-5.0, -3.0, 0.0], max: [-4.95, -2.95, 0.72]}
  - {name: table-sw-leg2, min: [-3.85, -3.0, 0.0], max: [-3.8, -2.95, 0.72]}
  - {name: table-sw-leg3, min: [-5.0, -2.25, 0.0], max: [-4.95, -2.2, 0.72]}
  - {name: table-sw-leg4, min: [-3.85, -2.25, 0.0], max: [-3.8, -2.2, 0.72]}
  # north-west room: a sofa (seat and back) and a shelf
  - {name: sofa-seat, min: [-6.0, 3.5, 0.0], max: [-4.0, 4.3, 0.45]}
  - {name: sofa-back, min: [-6.0, 4.3, 0.0], max: [-4.0, 4.5, 0.9]}
  - {name: shelf-board-1, min: [-1.0, 3.6, 0.4], max: [-0.1, 4.2, 0.43]}
  - {name: shelf-board-2, min: [-1.0, 3.6, 0.9], max: [-0.1, 4.2, 0.93]}
  - {name: shelf-side-1, min: [-1.0, 3.55, 0.0], max: [-0.1, 3.6, 1.2]}
  - {name: shelf-side-2, min: [-1.0, 4.2, 0.0], max: [-0.1, 4.25, 1.2]}
  # south-east room: a bed and a desk
  - {name: bed, min: [4.5, -4.9, 0.0], max: [6.5, -3.0, 0.55]}
  - {name: desk-top, min: [1.0, -4.6, 0.72], max: [2.4, -3.9, 0.76]}
  - {name: desk-side-1, min: [1.0, -4.6, 0.0], max: [1.05, -3.9, 0.72]}
  - {name: desk-side-2, min: [2.35, -4.6, 0.0], max: [2.4, -3.9, 0.72]}
  # north-east room: a dining table on four legs and a cabinet
  - {name: table-ne-top, min: [3.0, 2.0, 0.72], max: [4.6, 3.0, 0.76]}
  - {name: table-ne-leg1, min: [3.0, 2.0, 0.0], max: [3.05, 2.05, 0.72]}
  - {name: table-ne-leg2, min: [4.55, 2.0, 0.0], max: [4.6, 2.05, 0.72]}
  - {name: table-ne-leg3, min: [3.0, 2.95, 0.0], max: [3.05, 3.0, 0.72]}
  - {name: table-ne-leg4, min: [4.55, 2.95, 0.0], max: [4.6, 3.0, 0.72]}
  - {name: cabinet, min: [6.2, 3.5, 0.0], max: [6.9, 4.9, 1.0]}
objects:
  - id: cup
    size: 0.12
    # on the NE table, on the SE desk, under the NE table, on the NW shelf's lower board
    positions: [[3.8, 2.5, 0.82], [1.7, -4.2, 0.82], [3.6, 2.6, 0.06], [-0.5, 3.9, 0.49]]
  - id: toy
    size: 0.12
    # under the SW table, behind the sofa (floor), on the SE bed, on the SW floor by the wall
    positions: [[-4.4, -2.6, 0.06], [-5.0, 4.7, 0.06], [5.5, -4.0, 0.61], [-6.6, -1.0, 0.06]]
detector: {true_positive: 0.9, false_positive: 0.0, boxes: true, occlusion: true}
find_tolerance: 0.1
budget_s: 600
