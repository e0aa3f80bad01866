# Boston Dynamics Spot with the arm's gripper camera (thesis, "Deployment on the
# Boston Dynamics Spot"): local regions of about 9 m^2 x 1.5 m (two tables and a
# board) or 7.5 m^2 x 2.2 m (kitchen); 32^3 octree; gripper depth ~1.5 m.
# Frames: world = Spot's `vision` frame (visual-inertial odometry: fixed to the world, drifts
# slowly over a long search; the thesis localized in a GraphNav map instead), meters, z up.
# Run: genmos-spot --config configs/spot.yaml --robot HOST (clients/spot/README.md).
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
  # reach_min / reach_max: unset = the region box (centered on the camera at the start);
  # set them per site in vision-frame coordinates to bound the gripper camera height.
reward:
  cost_per_s: 1.0            # a second of motion (walking dominates)
motion:
  linear_speed: 0.7          # m/s, Spot walking in a cluttered room
  angular_speed: 0.8         # rad/s, body turn + gripper camera rotation
  base: free                 # the arm holds the gripper camera over furniture; for a body-camera
                             # search set mobile, base_radius 0.55 and floor_z (vision frame) per site
planner:
  type: pouct
  planning_time: 1.0         # real robot: 1 s of thinking per step
  num_sims: 0                # 0 = use planning_time
  max_depth: 10
seed: 0

# The Spot client's own settings (removed before the agent config goes to the server).
# Every key is optional; the values below are the defaults unless marked "site".
spot:
  robot_id: spot             # agent id on the GenMOS server
  port: 443                  # the robot's secure gRPC port
  ca_cert: null              # robot CA PEM; null = the CA bundled with bosdyn-client
  client_name: genmos-spot
  rpc_timeout_s: 10.0
  time_sync_timeout_s: 5.0
  power_on: false            # true: power the motors on and stand at start (needs an E-Stop endpoint)
  power_off_at_exit: false   # true: sit and power off when the client exits
  stop_retry_s: 5.0          # keep retrying the stop command this long if the connection fails
  world_frame: vision
  hand_frame: hand
  body_frame: body
  find_gripper: true         # signal a Find by opening and closing the gripper
  hand:
    color_source: hand_color_image
    depth_source: hand_depth_in_hand_color_frame   # depth registered into the color camera
    color_format: raw        # raw | jpeg (jpeg saves bandwidth; not decoded for camera_images)
  cloud:
    use_hand: true
    body_depth_sources: [frontleft_depth, frontright_depth, left_depth, right_depth, back_depth]
    min_depth_m: 0.15
    max_depth_m: 4.0
    stride: 2                # every 2nd pixel in rows and columns
    on_observe: true         # each observation also sends the hand depth cloud
  detector:
    type: network_compute_bridge   # or none
    service: object-detector # site: your network compute worker's name in the robot's directory
    model: genmos-objects    # site: its model (network_compute_bridge/identify_object.py --model-list)
    min_confidence: 0.5
    labels: {}               # site: model label -> object id, e.g. {columbia_book: book}; default same
    box_percentiles: [10.0, 90.0]
    depth_band_m: 0.25
    center_fraction: 0.5
    min_depth_pixels: 5
    min_box_size_m: 0.05
  motion:
    stand_distance_m: 0.8    # body origin stands this far behind the hand goal, facing it
    shoulder_offset_m: [0.29, 0.0, 0.22]
    arm_reach_m: 0.95
    max_walk_m: 6.0
    body_height_m: 0.0
    arm_move_s: 2.0          # least hand trajectory time; longer while the body walks
    move_timeout_s: 30.0
    feedback_interval_s: 0.1
    max_linear_speed: 0.5
    max_angular_speed: 0.8
