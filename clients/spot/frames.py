"""Spot frames <-> GenMOS poses.

The GenMOS world frame is Spot's ``vision`` frame by default: fixed to the
world as the robot's visual-inertial odometry estimates it, so it drifts
slowly over a long search. Image sensor
frames (``frame_name_image_sensor``) are optical: z forward, x right, y down;
GenMOS cameras look along +x, so poses pass through
:func:`genmos.client.geometry.optical_to_camera`. Spot quaternions are
(w, x, y, z) in its protos' field order; here every array is (x, y, z, w).
"""

from __future__ import annotations

import numpy as np
from bosdyn.client import frame_helpers, math_helpers

from genmos.client.geometry import matrix_to_quat, optical_to_camera, quat_to_matrix
from genmos.client.types import Pose


class FrameError(LookupError):
    """A frame is missing from a transform snapshot (or the snapshot is not a valid tree)."""


def se3_to_matrix(tf) -> np.ndarray:
    """A ``math_helpers.SE3Pose`` or ``geometry_pb2.SE3Pose`` -> 4x4 float64 homogeneous matrix."""
    if not isinstance(tf, math_helpers.SE3Pose):
        tf = math_helpers.SE3Pose.from_proto(tf)
    q = (tf.rot.x, tf.rot.y, tf.rot.z, tf.rot.w)
    n = float(np.linalg.norm(q))
    if not n > 0:
        raise ValueError("transform has a zero quaternion")
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(np.asarray(q) / n)
    m[:3, 3] = (tf.x, tf.y, tf.z)
    return m


def matrix_to_se3(m: np.ndarray) -> math_helpers.SE3Pose:
    """4x4 homogeneous matrix -> ``math_helpers.SE3Pose``."""
    x, y, z, w = matrix_to_quat(m[:3, :3])
    return math_helpers.SE3Pose(float(m[0, 3]), float(m[1, 3]), float(m[2, 3]), math_helpers.Quat(w, x, y, z))


def matrix_to_pose(m: np.ndarray) -> Pose:
    """4x4 homogeneous matrix -> GenMOS Pose (position, quaternion x, y, z, w)."""
    return Pose(tuple(float(v) for v in m[:3, 3]), matrix_to_quat(m[:3, :3]))


def pose_to_matrix(p: Pose) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(p.orientation)
    m[:3, 3] = p.position
    return m


def snapshot_tform(snapshot, frame_a: str, frame_b: str) -> np.ndarray:
    """``a_tform_b`` from a FrameTreeSnapshot as a 4x4 matrix; FrameError if either frame is unknown."""
    try:
        tf = frame_helpers.get_a_tform_b(snapshot, frame_a, frame_b)
    except (frame_helpers.ValidateFrameTreeError, ValueError) as e:
        raise FrameError(f"the transform snapshot is not a valid frame tree ({type(e).__name__})") from None
    if tf is None:
        known = sorted(snapshot.child_to_parent_edge_map.keys())
        missing = [f for f in (frame_a, frame_b) if f not in snapshot.child_to_parent_edge_map]
        raise FrameError(f"frame(s) {missing} not in the transform snapshot (known frames: {known})")
    return se3_to_matrix(tf)


def world_tform_sensor(image_response, world_frame: str = frame_helpers.VISION_FRAME_NAME) -> np.ndarray:
    """The image sensor's (optical) pose in the world frame, from the image's own transform snapshot."""
    shot = image_response.shot
    return snapshot_tform(shot.transforms_snapshot, world_frame, shot.frame_name_image_sensor)


def camera_pose_from_image(image_response, world_frame: str = frame_helpers.VISION_FRAME_NAME) -> Pose:
    """GenMOS camera pose (x forward) of the camera that took ``image_response``, in the world frame."""
    return optical_to_camera(matrix_to_pose(world_tform_sensor(image_response, world_frame)))


def transform_points(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply the 4x4 transform ``m`` to (N, 3) points."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    return pts @ m[:3, :3].T + m[:3, 3]
