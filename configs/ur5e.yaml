# UR5e arm on a table with a gripper camera, label-only detections (thesis,
# "Deployment on the Universal Robotics UR5e Robotic Arm"): find a cup on or
# under a nearby table. Frames: world = the arm base frame, meters, z up.
search_region:
  octree_size: 16
  res: 0.1                   # 1.6 m cube: the arm's reach (~0.85 m) plus the next table
  region_size: [1.6, 1.6, 1.2]
  center: [0.5, 0.0, 0.4]    # toward the far table; base frame is fixed, so a fixed center
  prior_from_occupancy: true
  occupancy_fill_height: false   # the cup may be slightly under the table
  inflation: 0.05            # the arm moves precisely; small margin
objects:
  - {id: cup, size: 0.1}     # red cup
detectors:
  cup: {fov_deg: 60, aspect: 1.33, near: 0.1, far: 1.2, true_positive: 0.7, false_positive: 0.02}   # wrist RGB camera, COCO detector, label-only
view_graph:
  num_nodes: 6               # few reachable viewpoints (motion planning often fails)
  sep: 0.25
  resample_threshold: 0.4
  reach_min: [-0.3, -0.8, 0.15]  # box inside the arm's ~0.85 m reach, base frame, m
  reach_max: [0.85, 0.8, 0.9]
reward:
  cost_per_s: 1.0            # a second of arm motion
motion:                      # what the arm's camera does (tool speed, wrist rotation)
  linear_speed: 0.25         # m/s, a cautious tool speed near people
  angular_speed: 1.0         # rad/s
planner:
  type: pouct
  planning_time: 0.5
  max_depth: 6
seed: 0
