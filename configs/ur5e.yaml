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
# --- the genmos-ur5e client's own settings (removed before the config goes to the server) ---
ur5e:
  robot_id: ur5e
  arm: arm-1                 # Viam resource names (the app's defaults for new resources)
  camera: camera-1           # the wrist camera: get_point_cloud (PCD) and get_images
  gripper: gripper-1         # Find = open then grab; null = no signal
  vision: vision-1           # vision service run on the camera (e.g. an MS-COCO detector)
  image_sources: []          # get_images filter_source_names; [] = every image
  connection:
    credentials: api_key     # api_key from VIAM_API_KEY / VIAM_API_KEY_ID | none
    api_key_env: VIAM_API_KEY
    api_key_id_env: VIAM_API_KEY_ID
    insecure: false          # plain-text gRPC; with disable_webrtc only without credentials
    disable_webrtc: false    # true: dial host:port directly (local network), no WebRTC signaling
    dial_timeout_s: 20
    initial_connection_attempts: 3
    call_timeout_s: 30
    move_timeout_s: 120
  motion:
    use_motion_service: false    # true: Motion.move (planning, obstacles) instead of Arm.move_to_position
    service: builtin
    component: null              # frame to move (default the arm); e.g. the camera if its frame is configured
    reference_frame: world       # motion mode: this Viam frame is the GenMOS world frame
  frames:
    base_in_world: {position: [0.0, 0.0, 0.0], orientation: [0.0, 0.0, 0.0, 1.0]}   # arm base in the world
    # camera frame (z out of the lens, x right, y down) in the end-effector (flange) frame: MEASURE YOURS
    camera_in_ee: {position: [0.0, -0.06, 0.04], orientation: [0.0, 0.0, 0.0, 1.0]}
  cloud:
    units: m                 # the RDK writes PCDs in metres; mm for cameras that send millimetres
    frame: camera            # camera: the PCD is in the camera frame | world: already in the world frame
    crop_min: null           # null: crop to the search region above
    crop_max: null
    every_step: true         # send a fresh cloud with every observation
  detector:
    labels: {cup: cup}       # vision class_name -> object id (label-only detections, as the thesis)
    min_confidence: 0.5
  snap:                      # thesis work-around: go to the nearest known-reachable viewpoint
    enabled: false
    viewpoints: []           # [{position: [x, y, z], orientation: [x, y, z, w]}, ...] camera poses, world
  level:                     # thesis work-around: roll the wrist so the image is level after each move
    enabled: false
    joint_index: 5           # UR5e wrist 3
    joint_sign: 1.0
