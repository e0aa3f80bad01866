version: 1
name: kitchen-couch
# Hard because: one target (a remote) lies on the floor under a couch, in a 0.12 m gap between
# the floor and the couch's base: only low viewpoints (camera 0.15-0.3 m high) in front of the
# couch see it, at a grazing angle, and every high view rules the floor out wrongly unless it
# reasons about occlusion. The other target (a mug) rests on a surface: counters, the dining
# table, the couch seat, the coffee table, the fridge or cabinet tops, or the floor.
# A kitchen + living area, 3.2 x 3.2 x 2.4 m (octree 32 at 0.1 m); free-flying camera (a mobile
# manipulator's wrist), occlusion-aware detector, true positive 0.9.
region: {center: [0.0, 0.0, 1.1], size: [3.2, 3.2, 2.4]}   # z from -0.1 to 2.3
robot:
  start: {position: [-1.0, -0.5, 1.3], yaw_deg: 45, pitch_deg: 20}
  camera: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0}
  speed: {linear: 1.0, angular: 0.87}
  reach: {min: [-1.5, -1.5, 0.15], max: [1.5, 1.5, 1.9]}
obstacles:
  - {name: floor, min: [-1.6, -1.6, -0.1], max: [1.6, 1.6, -0.01]}
  # counter run and upper cabinets along the -y wall, a fridge beside them
  - {name: counter, min: [-1.6, -1.6, 0.0], max: [0.6, -1.0, 0.96]}
  - {name: upper_cabinets, min: [-1.6, -1.6, 1.46], max: [0.6, -1.25, 2.16]}
  - {name: fridge, min: [0.7, -1.6, 0.0], max: [1.4, -0.9, 1.86]}
  # dining table (top 0.72-0.76 m on four legs)
  - {name: table_top, min: [-1.4, -0.1, 0.72], max: [-0.4, 0.7, 0.76]}
  - {name: table_leg1, min: [-1.4, -0.1, 0.0], max: [-1.35, -0.05, 0.72]}
  - {name: table_leg2, min: [-0.45, -0.1, 0.0], max: [-0.4, -0.05, 0.72]}
  - {name: table_leg3, min: [-1.4, 0.65, 0.0], max: [-1.35, 0.7, 0.72]}
  - {name: table_leg4, min: [-0.45, 0.65, 0.0], max: [-0.4, 0.7, 0.72]}
  # couch against the +y wall: base 0.12-0.46 m on short legs (the gap under it is 0.12 m),
  # backrest and two arms
  - {name: couch_base, min: [-0.2, 0.7, 0.12], max: [1.4, 1.6, 0.46]}
  - {name: couch_back, min: [-0.2, 1.35, 0.46], max: [1.4, 1.6, 0.86]}
  - {name: couch_arm1, min: [-0.2, 0.7, 0.46], max: [0.0, 1.35, 0.66]}
  - {name: couch_arm2, min: [1.2, 0.7, 0.46], max: [1.4, 1.35, 0.66]}
  - {name: couch_leg1, min: [-0.2, 0.7, 0.0], max: [-0.15, 0.75, 0.12]}
  - {name: couch_leg2, min: [1.35, 0.7, 0.0], max: [1.4, 0.75, 0.12]}
  - {name: couch_leg3, min: [-0.2, 1.55, 0.0], max: [-0.15, 1.6, 0.12]}
  - {name: couch_leg4, min: [1.35, 1.55, 0.0], max: [1.4, 1.6, 0.12]}
  # coffee table in front of the couch (top 0.42-0.46 m on a central pedestal)
  - {name: coffee_top, min: [0.2, -0.05, 0.42], max: [1.0, 0.4, 0.46]}
  - {name: coffee_pedestal, min: [0.5, 0.08, 0.0], max: [0.7, 0.28, 0.42]}
objects:
  - id: remote
    size: [0.16, 0.06, 0.05]
    positions: [[0.3, 1.05, 0.025], [0.9, 1.2, 0.025], [0.55, 0.95, 0.025], [1.1, 0.9, 0.025]]
  - {id: mug, size: 0.1, place: surface}
detector: {true_positive: 0.9, false_positive: 0.0, boxes: true, occlusion: true}
budget_s: 180
