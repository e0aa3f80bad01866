"""Frame and rotation helpers for robot adapters (numpy only).

Conventions (the wire's, see docs/robot-adapter.md):

- World frame: metres, z up. Quaternions are (x, y, z, w), unit length.
- GenMOS camera frame: the camera looks along its +x axis, +y to its left,
  +z up (REP-103 body axes). Optical frame (OpenCV, ROS ``*_optical_frame``,
  Spot's image sensors): +z forward, +x right, +y down.
- Yaw is the heading of the camera's +x axis about world z (0 along world +x,
  counter-clockwise positive). Pitch is the rotation about the camera's y
  axis; positive pitch looks **down** (the REP-103 sense). The camera's
  orientation is ``Rz(yaw) @ Ry(pitch)``; roll is not used.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from genmos.client.types import Pose

# Columns: the GenMOS camera axes (forward, left, up) written in the optical frame.
OPTICAL_R_CAMERA = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


# --- quaternions ------------------------------------------------------------------------------
def quat_wxyz_to_xyzw(q: Sequence[float]) -> tuple[float, float, float, float]:
    """(w, x, y, z) -> (x, y, z, w)."""
    w, x, y, z = (float(v) for v in q)
    return (x, y, z, w)


def quat_xyzw_to_wxyz(q: Sequence[float]) -> tuple[float, float, float, float]:
    """(x, y, z, w) -> (w, x, y, z) (e.g. for Spot's ``arm_pose_command``, which takes qw first)."""
    x, y, z, w = (float(v) for v in q)
    return (w, x, y, z)


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> 3x3 rotation matrix; raises ValueError if not ~unit."""
    x, y, z, w = _unit_quat(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """3x3 rotation matrix -> unit quaternion (x, y, z, w) with w >= 0."""
    r = np.asarray(r, dtype=np.float64)
    if r.shape != (3, 3):
        raise ValueError(f"rotation matrix must be 3x3, got shape {r.shape}")
    # Choose the largest of (w, x, y, z) to divide by (numerically stable branch).
    t = np.trace(r)
    cand = np.array([t, r[0, 0], r[1, 1], r[2, 2]])
    i = int(np.argmax(cand))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = np.array([(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4])
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s])
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(v) for v in q)


def _unit_quat(q: Sequence[float]) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"a quaternion is 4 finite numbers (x, y, z, w), got {q.tolist()}")
    n = np.linalg.norm(q)
    if abs(n - 1.0) > 1e-3:
        raise ValueError(f"quaternion {q.tolist()} has norm {n:.4g}; it must be unit length")
    return q / n


# --- yaw / pitch / look-at ----------------------------------------------------------------------
def quat_from_yaw_pitch(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """Orientation ``Rz(yaw) @ Ry(pitch)`` as (x, y, z, w); radians, positive pitch looks down."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    # (0, 0, sy, cy) * (0, sp, 0, cp)
    return (float(-sy * sp), float(cy * sp), float(sy * cp), float(cy * cp))


def yaw_pitch_from_quat(q: Sequence[float]) -> tuple[float, float]:
    """(yaw, pitch) in radians of the camera's +x axis for orientation ``q`` (x, y, z, w); roll ignored.

    Pitch is in [-pi/2, pi/2]; looking straight up or down gives yaw 0.
    """
    fwd = quat_to_matrix(q)[:, 0]
    horiz = float(np.hypot(fwd[0], fwd[1]))
    yaw = float(np.arctan2(fwd[1], fwd[0])) if horiz > 1e-12 else 0.0
    return yaw, float(np.arctan2(-fwd[2], horiz))


def look_at(position: Sequence[float], target: Sequence[float]) -> Pose:
    """Camera pose at ``position`` whose +x axis points at ``target`` (no roll: +y stays horizontal)."""
    p = _vec3(position, "position")
    d = _vec3(target, "target") - p
    if np.linalg.norm(d) < 1e-9:
        raise ValueError("look_at: target coincides with position; there is no direction to look")
    horiz = float(np.hypot(d[0], d[1]))
    yaw = float(np.arctan2(d[1], d[0])) if horiz > 1e-12 else 0.0
    pitch = float(np.arctan2(-d[2], horiz))
    return Pose(tuple(float(v) for v in p), quat_from_yaw_pitch(yaw, pitch))


# --- optical <-> camera -------------------------------------------------------------------------
def optical_to_camera(pose: Pose) -> Pose:
    """``world_tform_optical`` (z forward, x right, y down) -> ``world_tform_camera`` (x forward)."""
    r = quat_to_matrix(pose.orientation) @ OPTICAL_R_CAMERA
    return Pose(tuple(pose.position), matrix_to_quat(r))


def camera_to_optical(pose: Pose) -> Pose:
    """``world_tform_camera`` (x forward, z up) -> ``world_tform_optical`` (z forward, y down)."""
    r = quat_to_matrix(pose.orientation) @ OPTICAL_R_CAMERA.T
    return Pose(tuple(pose.position), matrix_to_quat(r))


# --- points --------------------------------------------------------------------------------------
def transform_points(world_tform_frame: Pose, points) -> np.ndarray:
    """(N, 3) float64 world points of ``points`` (N, 3) given in the frame whose world pose is
    ``world_tform_frame`` (e.g. a depth cloud in the optical frame with ``camera_to_optical(pose)``)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {p.shape}")
    return p @ quat_to_matrix(world_tform_frame.orientation).T + _vec3(world_tform_frame.position, "position")


# --- reach ----------------------------------------------------------------------------------------
def clip_to_reach(
    goal_pose: Pose,
    reach_min: Sequence[float],
    reach_max: Sequence[float],
    look_distance: float = 1.0,
) -> Pose:
    """The reachable camera pose closest to ``goal_pose`` that still looks along its view ray.

    ``reach_min`` / ``reach_max`` bound the camera position (world frame, metres); an axis may
    be degenerate (min == max: a rail, a fixed height). A goal inside the box is returned as
    is. Otherwise the camera slides along the goal's view ray (the line through the goal
    position along its +x axis) to the point of the ray inside the box nearest the goal,
    keeping the orientation. If the ray misses the box, the position is clipped to the box and
    the camera is re-aimed at the point ``look_distance`` m ahead of the goal on its view ray.
    """
    lo, hi = _vec3(reach_min, "reach_min"), _vec3(reach_max, "reach_max")
    if np.any(lo > hi):
        raise ValueError(f"reach_min {lo.tolist()} exceeds reach_max {hi.tolist()} on some axis")
    p = _vec3(goal_pose.position, "goal position")
    if np.all((p >= lo) & (p <= hi)):
        return goal_pose
    fwd = quat_to_matrix(goal_pose.orientation)[:, 0]
    t_lo, t_hi = _ray_box_interval(p, fwd, lo, hi)
    if t_lo <= t_hi:  # the view ray's line crosses the box: nearest crossing point to the goal
        t = t_lo if abs(t_lo) <= abs(t_hi) else t_hi
        if t_lo <= 0.0 <= t_hi:
            t = 0.0
        q = np.clip(p + t * fwd, lo, hi)
        return Pose(tuple(float(v) for v in q), tuple(goal_pose.orientation))
    clipped = np.clip(p, lo, hi)
    return look_at(clipped, p + look_distance * fwd)


def _ray_box_interval(p, d, lo, hi, tol=1e-9) -> tuple[float, float]:
    """Parameter interval [t_lo, t_hi] of the line p + t d inside the box (t_lo > t_hi: misses)."""
    t_lo, t_hi = -np.inf, np.inf
    for a in range(3):
        if abs(d[a]) < 1e-12:
            if p[a] < lo[a] - tol or p[a] > hi[a] + tol:
                return 1.0, 0.0
            continue
        t1, t2 = (lo[a] - p[a]) / d[a], (hi[a] - p[a]) / d[a]
        t_lo, t_hi = max(t_lo, min(t1, t2)), min(t_hi, max(t1, t2))
    return float(t_lo), float(t_hi)


def _vec3(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, z), got {np.asarray(v).tolist()}")
    return a
