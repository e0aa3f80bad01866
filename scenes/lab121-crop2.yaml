version: 1
name: lab121-crop2
# Hard because: real clutter with occlusion on. A second crop of the lab121 lidar map: the
# shelf block (x -0.7..0.1, full height, dense boxes and objects) and the open floor in front
# of it; the targets are placed uniformly in the map's free space, so many sit inside the
# clutter where only a few viewpoints see them past the shelf's contents, or float in the open.
# Some placements may be visible from no reachable viewpoint at all. The map stays outside the
# repository ($GENMOS_DATA/lab121/points.npy); the suite skips this scene when it is absent.
region: {center: [0.2, 0.0, 0.3], size: [2.0, 2.4, 1.6]}   # x -0.8..1.2, y -1.2..1.2, z -0.5..1.1
environment_cloud: $GENMOS_DATA/lab121/points.npy
robot:
  start: {position: [0.9, 0.0, 0.4], yaw_deg: 180, pitch_deg: 10}
  camera: {fov_deg: 60, aspect: 1.0, near: 0.2, far: 2.0}
  speed: {linear: 1.0, angular: 0.87}
  reach: {min: [-0.75, -1.15, -0.3], max: [1.15, 1.15, 1.0]}
objects:
  - {id: book, size: [0.14, 0.08, 0.1], place: free}
  - {id: cup, size: 0.12, place: free}
detector: {true_positive: 0.9, false_positive: 0.0, boxes: true, occlusion: true}
budget_s: 180
