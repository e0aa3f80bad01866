"""GenMOS client for the Kinova MOVO (ROS 1) through rosbridge with roslibpy.

Modules: ``settings`` (the config's ``movo:`` section), ``connection`` (the rosbridge
websocket), ``tf`` (a TF buffer fed by /tf and /tf_static), ``cloud`` (PointCloud2
decoding), ``images`` (sensor_msgs/Image decoding), ``detections`` (Detection3DArray -> world detections), ``kinematics`` (base +
torso + pan/tilt <-> Kinect pose), ``motion`` (MoveBase, trajectories, stop), ``robot``
(:class:`~genmos_clients.movo.robot.MovoRobot`, the Robot protocol) and ``main`` (the
``genmos-movo`` command).
"""
