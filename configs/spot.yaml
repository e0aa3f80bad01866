# Boston Dynamics Spot with the arm's gripper camera (thesis, "Deployment on the
# Boston Dynamics Spot"): local regions of about 9 m^2 x 1.5 m (two tables and a
# board) or 7.5 m^2 x 2.2 m (kitchen); 32^3 octree; gripper depth ~1.5 m.
# Frames: world = the GraphNav map frame, meters, z up.
search_region:
  octree_size: 32            # thesis: 32 x 32 x 32 on Spot
  res: 0.1                   # 3.2 m cube covers 3.0 x 3.0 x 1.5 m
  region_size: [3.0, 3.0, 1.5]   # first evaluation region (9 m^2 x 1.5 m)
  center: null               # the camera position when the search starts
  prior_from_occupancy: true # targets lie on tables, floor, counters
  occupancy_fill_height: false   # targets may be under tables
  inflation: 0.25            # the arm plans without collision checks: keep 0.25 m clear
objects:
  - {id: book, size: [0.2, 0.15, 0.04]}   # Columbia/Robot book, m
  - {id: cat, size: 0.15}                 # toy cat
detectors:
  book: {fov_deg: 54, aspect: 1.33, near: 0.15, far: 1.5, true_positive: 0.8, false_positive: 0.05}   # gripper RGB-D, depth ~1.5 m
  cat: {fov_deg: 54, aspect: 1.33, near: 0.15, far: 1.5, true_positive: 0.8, false_positive: 0.05}
view_graph:
  num_nodes: 10
  sep: 0.75                  # Spot walks: coarser graph (thesis range 0.4-0.75 m)
  resample_threshold: 0.4
  # reach_min / reach_max: unset = the region box (the region center moves with the robot);
  # set them per site in map coordinates to bound the gripper camera height.
reward:
  cost_per_s: 1.0            # a second of motion (walking dominates)
motion:
  linear_speed: 0.7          # m/s, Spot walking in a cluttered room
  angular_speed: 0.8         # rad/s, body turn + gripper camera rotation
planner:
  type: pouct
  planning_time: 1.0         # real robot: 1 s of thinking per step
  num_sims: 0                # 0 = use planning_time
  max_depth: 10
seed: 0
