version: 1
name: lobby-64
# Hard because: a 6.4 x 6.4 x 2.4 m lobby (octree 64 at 0.1 m, 8x the cells of the 3.2 m
# scenes) with a 2 m camera range: most of the region is out of view from anywhere, travel is
# long, and the robot is a mobile base (radius 0.25 m, 0.5 m high) that must drive around the
# furniture's footprints - viewpoints above the desk, benches or tables cannot be reached at all.
# Pillars, a reception desk, two benches, planters, a coffee table and a free-standing notice
# board; three targets rest on a surface (mostly the floor). Occlusion-aware, true positive 0.9.
region: {center: [0.0, 0.0, 1.1], size: [6.4, 6.4, 2.4]}   # z from -0.1 to 2.3
robot:
  start: {position: [-2.6, -1.2, 1.2], yaw_deg: 0, pitch_deg: 15}
  camera: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0}
  speed: {linear: 1.0, angular: 0.87}
  reach: {min: [-3.0, -3.0, 0.3], max: [3.0, 3.0, 1.7]}
  base: {type: mobile, radius: 0.25, height: 0.5, floor: 0.0}
  clearance: 0.05
obstacles:
  - {name: floor, min: [-3.2, -3.2, -0.1], max: [3.2, 3.2, -0.01]}
  - {name: pillar1, min: [-1.8, -1.8, 0.0], max: [-1.4, -1.4, 2.3]}
  - {name: pillar2, min: [1.4, -1.8, 0.0], max: [1.8, -1.4, 2.3]}
  - {name: pillar3, min: [-1.8, 1.4, 0.0], max: [-1.4, 1.8, 2.3]}
  - {name: pillar4, min: [1.4, 1.4, 0.0], max: [1.8, 1.8, 2.3]}
  - {name: desk, min: [2.0, -0.7, 0.0], max: [2.8, 0.7, 1.06]}
  - {name: bench1_seat, min: [-2.6, 2.4, 0.40], max: [-1.0, 2.8, 0.46]}
  - {name: bench1_foot1, min: [-2.6, 2.4, 0.0], max: [-2.5, 2.8, 0.40]}
  - {name: bench1_foot2, min: [-1.1, 2.4, 0.0], max: [-1.0, 2.8, 0.40]}
  - {name: bench2_seat, min: [-2.6, -2.8, 0.40], max: [-1.0, -2.4, 0.46]}
  - {name: bench2_foot1, min: [-2.6, -2.8, 0.0], max: [-2.5, -2.4, 0.40]}
  - {name: bench2_foot2, min: [-1.1, -2.8, 0.0], max: [-1.0, -2.4, 0.40]}
  - {name: planter1, min: [2.4, 2.4, 0.0], max: [3.0, 3.0, 0.76]}
  - {name: planter2, min: [2.4, -3.0, 0.0], max: [3.0, -2.4, 0.76]}
  - {name: planter3, min: [-3.2, -0.3, 0.0], max: [-2.8, 0.3, 0.76]}
  - {name: coffee_top, min: [-0.4, -0.4, 0.42], max: [0.4, 0.4, 0.46]}
  - {name: coffee_pedestal, min: [-0.1, -0.1, 0.0], max: [0.1, 0.1, 0.42]}
  - {name: notice_board, min: [-0.05, 1.0, 0.0], max: [0.05, 2.6, 1.8]}
objects:
  - {id: keys, size: 0.1, place: surface}
  - {id: badge, size: 0.1, place: surface}
  - {id: bag, size: [0.3, 0.15, 0.25], place: surface}
detector: {true_positive: 0.9, false_positive: 0.0, boxes: true, occlusion: true}
budget_s: 180
