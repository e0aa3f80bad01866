# Kinova MOVO (mobile base, extensible torso, pan-tilt head with a Kinect V2):
# a small living room (thesis, "Deployment on the Kinova MOVO Robot").
# Frames: world = the ROS map frame, meters, z up.
search_region:
  octree_size: 32
  res: 0.125                 # 32 x 0.125 = 4 m cube for a 4 x 4 m room
  region_size: [4.0, 4.0, 1.6]   # floor to torso-reachable height, m
  center: null
  prior_from_occupancy: true
  occupancy_fill_height: false   # the cat may be under furniture
  inflation: 0.35            # MOVO's base is wide and bumps into obstacles
objects:
  - {id: cat, size: 0.15}    # the toy cat of the evaluation
detectors:
  cat: {fov_deg: 70, aspect: 1.2, near: 0.5, far: 3.0, true_positive: 0.7, false_positive: 0.05}   # Kinect V2: 70 deg, 0.5-4.5 m depth; detector unreliable
view_graph:
  num_nodes: 8               # slow robot: fewer, farther-apart views
  sep: 0.75
  resample_threshold: 0.4
  # reach_min / reach_max: unset = the region box; set per room in map coordinates
  # (head camera height 1.0-1.5 m with the torso down/up).
reward:
  cost_per_s: 1.0            # a second of motion; MOVO's slowness comes from its speeds
motion:
  linear_speed: 0.4          # m/s, MOVO's base in a room
  angular_speed: 0.6         # rad/s, base turn / pan-tilt head
planner:
  type: pouct
  planning_time: 1.0
  max_depth: 8
seed: 0
