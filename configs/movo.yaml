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
  base: mobile               # the head camera rides the base: paths go around furniture footprints
  base_radius: 0.35          # m, MOVO's base footprint
  base_height: 0.6           # m, furniture up to this height blocks the base (tables do)
  floor_z: 0.0               # the map frame's floor
planner:
  type: pouct
  planning_time: 1.0
  max_depth: 8
seed: 0

# The client's own settings (genmos-movo; removed before the config goes to the server).
# Defaults are Kinova's MOVO stack names (movo_common / movo_robot, ROS 1); see
# clients/movo/README.md. Every key is optional.
movo:
  robot_id: movo
  transport: asyncio                 # roslibpy transport: asyncio | twisted
  connect_timeout_s: 10
  # frames
  world_frame: map                   # the frame move_base goals and GenMOS poses are in
  base_frame: base_link
  camera_frame: kinect2_rgb_optical_frame   # robot_state_publisher's Kinect V2 color frame
  camera_frame_is_optical: true      # z forward; converted to GenMOS's x-forward camera
  camera_pose_topic: null            # or a geometry_msgs/PoseStamped topic of camera_frame instead of TF
  tf_topic: /tf
  tf_static_topic: /tf_static
  tf_timeout_s: 3
  # perception
  cloud_topic: /kinect2/sd/points    # sensor_msgs/PointCloud2 (kinect2_bridge + depth_image_proc)
  cloud_throttle_ms: 500             # rosbridge sends at most one cloud per this many ms
  cloud_timeout_s: 5
  observe_cloud: false               # also send a fresh cloud with every observation
  detections_topic: /genmos/detections   # vision_msgs/Detection3DArray from your detector node
  detection_timeout_s: 2             # wait this long for a fresh detection message
  detection_labels: {}               # vision_msgs class id -> object id, e.g. {"7": cat}
  min_score: 0.0
  image_topics: {}                   # recorded by the loop, e.g. {color: /kinect2/qhd/image_color_rect,
                                     #   depth: /kinect2/qhd/image_depth_rect} (sensor_msgs/Image)
  image_throttle_ms: 1000
  # motion
  move_base_action: /movo_move_base  # MOVO's MoveBase server (plain navigation stacks: /move_base)
  torso_action: /movo/torso_controller/follow_joint_trajectory
  torso_joint: linear_joint
  head_action: /movo/head_controller/follow_joint_trajectory
  pan_joint: pan_joint
  tilt_joint: tilt_joint
  joint_states_topic: /joint_states  # sensor_msgs/JointState: where the torso and head start from
  torso_speed: 0.05                  # m/s, sets the trajectory duration
  head_speed: 0.5                    # rad/s
  base_timeout_s: 120
  joint_timeout_s: 30
  turn_base_beyond_rad: 0.5          # pan the head for smaller turns, turn the base for larger
  base_skip_m: 0.03                  # no move_base goal when the base is this close to its goal...
  base_skip_rad: 0.03                # ...and this close in yaw (only the torso and head move)
  base_reach_min: null               # [x, y] world box the camera may be driven to (null: anywhere)
  base_reach_max: null
  cmd_vel_topic: /movo/manual_override/cmd_vel   # stop(): zero geometry_msgs/Twist here
  stop_reconnect_timeout_s: 5
  kinematics:                        # movo_description's URDF
    pan_axis: [0.2744902, 0.0, 0.8703151]      # base_link -> pan axis at linear_joint 0, m
    tilt_offset: [0.0, -0.026, 0.09075]        # pan axis -> tilt axis, head frame, m
    camera_offset: [0.0350877, -0.069, 0.10026]  # tilt axis -> kinect2_rgb_optical_frame origin, camera frame, m
    pan_sign: -1                     # head yaw = base yaw + pan_sign * pan_joint
    tilt_sign: -1                    # pitch (positive down) = tilt_sign * tilt_joint
    torso_limits: [0.0, 0.472]
    pan_limits: [-1.5708, 1.5708]
    tilt_limits: [-1.5708, 1.5708]
  # find
  find_signal: speech                # speech | nod | none
  speech_topic: /movo/voice/text     # std_msgs/String spoken by movo_voice (sound_play)
  speech_text: "I found the {ids}"
  nod_rad: 0.3
  confirm_find: detection            # detection: ids seen in a fresh detection | declared: trust the planner
