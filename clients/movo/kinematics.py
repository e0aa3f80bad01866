"""MOVO's camera kinematics: base (x, y, yaw) + torso height + head pan/tilt <-> Kinect pose.

Model (settings.Kinematics; defaults from MOVO's URDF): the camera sits at

    p = base_xy + Rz(base_yaw) (pan_axis + [0, 0, torso])
          + Rz(head_yaw) (tilt_offset + Ry(pitch) camera_offset)

looking along ``Rz(head_yaw) Ry(pitch)`` x, with head_yaw = base_yaw + pan_sign * pan and
pitch = tilt_sign * tilt (GenMOS pitch: positive looks down). The base stands on the world's
z = 0 floor. :func:`solve` inverts it for a camera goal, after clipping the goal to what the
torso and the base area allow (:func:`genmos.client.geometry.clip_to_reach`, which keeps the
view on the goal's view ray).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from genmos.client.geometry import clip_to_reach, quat_from_yaw_pitch, yaw_pitch_from_quat
from genmos.client.types import Pose

from .settings import Kinematics

_FAR = 1.0e6  # x/y bound when the base area is not limited


@dataclass(frozen=True)
class JointGoal:
    """A whole-body command: base pose in the world frame, ``torso`` (m), ``pan``/``tilt`` (rad)."""

    base_x: float
    base_y: float
    base_yaw: float
    torso: float
    pan: float
    tilt: float


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    return float(math.atan2(math.sin(a), math.cos(a)))


def _head_offset(k: Kinematics, head_yaw: float, pitch: float) -> np.ndarray:
    return _rz(head_yaw) @ (np.asarray(k.tilt_offset) + _ry(pitch) @ np.asarray(k.camera_offset))


def forward(k: Kinematics, q: JointGoal) -> Pose:
    """World camera pose (GenMOS convention, x forward) of the joint configuration ``q``."""
    head_yaw = q.base_yaw + k.pan_sign * q.pan
    pitch = k.tilt_sign * q.tilt
    axis = np.array([q.base_x, q.base_y, 0.0]) + _rz(q.base_yaw) @ (np.asarray(k.pan_axis) + [0.0, 0.0, q.torso])
    p = axis + _head_offset(k, head_yaw, pitch)
    return Pose(tuple(float(v) for v in p), quat_from_yaw_pitch(head_yaw, pitch))


def reach_box(k: Kinematics, pitch: float, base_min=None, base_max=None) -> tuple[np.ndarray, np.ndarray]:
    """Camera position box for a view pitched ``pitch``: torso range in z, the base area in x/y."""
    hz = float(_head_offset(k, 0.0, pitch)[2])  # independent of the head yaw
    z0 = k.pan_axis[2] + hz
    lo = np.array([-_FAR, -_FAR, z0 + k.torso_limits[0]])
    hi = np.array([_FAR, _FAR, z0 + k.torso_limits[1]])
    if base_min is not None:
        lo[:2], hi[:2] = base_min, base_max
    return lo, hi


def clip_goal(k: Kinematics, goal: Pose, base_min=None, base_max=None) -> Pose:
    """The camera pose nearest ``goal`` within the tilt limits, torso range and base area."""
    pose = goal
    for _ in range(3):  # the reach box depends on the pitch, which re-aiming may change
        yaw, pitch = yaw_pitch_from_quat(pose.orientation)
        tilt = float(np.clip(pitch / k.tilt_sign, *k.tilt_limits))
        pitch = k.tilt_sign * tilt
        pose = Pose(tuple(pose.position), quat_from_yaw_pitch(yaw, pitch))
        lo, hi = reach_box(k, pitch, base_min, base_max)
        clipped = clip_to_reach(pose, lo, hi)
        if clipped == pose:
            break
        pose = clipped
    return pose


def solve(k: Kinematics, goal: Pose, current_base_yaw: float, turn_base_beyond: float = 0.5,
          base_min=None, base_max=None) -> tuple[JointGoal, Pose]:
    """Joint command for a camera ``goal`` and the camera pose it gives (== goal when reachable).

    The base keeps ``current_base_yaw`` and the head pans when the goal's yaw is within
    ``turn_base_beyond`` rad of it (and within the pan limits); otherwise the base turns to
    face the view and the pan returns to 0.
    """
    target = clip_goal(k, goal, base_min, base_max)
    yaw, pitch = yaw_pitch_from_quat(target.orientation)
    tilt = float(np.clip(pitch / k.tilt_sign, *k.tilt_limits))
    rel = wrap(yaw - current_base_yaw)
    pan = rel / k.pan_sign
    if abs(rel) <= turn_base_beyond and k.pan_limits[0] <= pan <= k.pan_limits[1]:
        base_yaw = current_base_yaw
    else:
        base_yaw, pan = yaw, 0.0
    axis = np.asarray(target.position) - _head_offset(k, yaw, k.tilt_sign * tilt)
    torso = float(np.clip(axis[2] - k.pan_axis[2], *k.torso_limits))
    base_xy = axis[:2] - (_rz(base_yaw) @ np.asarray(k.pan_axis))[:2]
    q = JointGoal(float(base_xy[0]), float(base_xy[1]), wrap(base_yaw), torso, float(pan), tilt)
    return q, forward(k, q)
