"""GenMOS poses <-> Viam poses, and rigid-transform composition.

GenMOS (the wire): metres, quaternion (x, y, z, w). Viam (``viam.proto.common.Pose``):
millimetres, and an orientation vector ``(o_x, o_y, o_z, theta)`` with ``theta`` in
degrees: the unit vector is where the frame's +z axis points and ``theta`` the rotation
about it, i.e. the rotation ``Rz(lon) @ Ry(lat) @ Rz(theta)`` with ``lat = acos(o_z)`` and
``lon = atan2(o_y, o_x)`` (RDK ``spatialmath``). The orientation conversion itself is the
SDK's (``viam.spatialmath``, parity-tested by Viam against the Go RDK).

Transforms read ``a_tform_b`` (the pose of frame b in frame a); ``compose(a_tform_b,
b_tform_c) == a_tform_c``.
"""

from __future__ import annotations

import numpy as np
from viam.proto.common import Pose as ViamPose
from viam.spatialmath import Quaternion

from genmos.client.geometry import matrix_to_quat, quat_to_matrix
from genmos.client.types import Pose

MM_PER_M = 1000.0
POLE_EPS = 1e-4  # RDK spatialmath defaultAngleEpsilon: |1 - |o_z|| below it is a pole


def pose_to_viam(pose: Pose) -> ViamPose:
    """GenMOS pose (m, quaternion x, y, z, w) -> Viam Pose (mm, orientation vector, theta in degrees)."""
    x, y, z, w = quat_to_unit(pose.orientation)
    px, py, pz = (float(v) * MM_PER_M for v in pose.position)
    return Quaternion(w, x, y, z).to_pose(px, py, pz)


def pose_from_viam(p: ViamPose) -> Pose:
    """Viam Pose (mm, orientation vector, degrees) -> GenMOS pose (m, unit quaternion x, y, z, w, w >= 0).

    An all-zero orientation vector (an unset proto) reads as the identity, as in the RDK.
    Within ``POLE_EPS`` of a pole (|o_z| ~ 1) the longitude is 0, the RDK's rule: viam-sdk
    0.85.1's spatialmath instead takes it from the tiny o_x / o_y residuals there (a tool
    looking straight down read back turned by up to 180 degrees about z), so the vector is
    set to its longitude-0 equivalent first.
    """
    vals = [p.x, p.y, p.z, p.o_x, p.o_y, p.o_z, p.theta]
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"Viam pose has non-finite values: {vals}")
    o = np.array([p.o_x, p.o_y, p.o_z], dtype=np.float64)
    n = float(np.linalg.norm(o))
    o = o / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])
    if 1.0 - abs(o[2]) <= POLE_EPS:
        o = np.array([np.sin(np.arccos(np.clip(o[2], -1.0, 1.0))), 0.0, o[2]])
    q = Quaternion.from_pose(ViamPose(x=p.x, y=p.y, z=p.z, o_x=o[0], o_y=o[1], o_z=o[2], theta=p.theta))
    quat = np.array([q.i, q.j, q.k, q.w], dtype=np.float64)
    quat /= np.linalg.norm(quat)
    if quat[3] < 0:
        quat = -quat
    pos = tuple(float(v) / MM_PER_M for v in (p.x, p.y, p.z))
    return Pose(pos, tuple(float(v) for v in quat))


def quat_to_unit(q) -> tuple[float, float, float, float]:
    """Validated unit quaternion (x, y, z, w) (ValueError if not finite or not ~unit length)."""
    quat_to_matrix(q)  # validates: 4 finite numbers of ~unit norm
    a = np.asarray(q, dtype=np.float64)
    a = a / np.linalg.norm(a)
    return tuple(float(v) for v in a)


# --- rigid transforms ------------------------------------------------------------------------
def to_matrix(pose: Pose) -> np.ndarray:
    """4x4 homogeneous matrix of ``pose``."""
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(pose.orientation)
    m[:3, 3] = pose.position
    return m


def from_matrix(m: np.ndarray) -> Pose:
    """Pose of a 4x4 homogeneous matrix (its rotation block must be orthonormal)."""
    return Pose(tuple(float(v) for v in m[:3, 3]), matrix_to_quat(m[:3, :3]))


def compose(a_tform_b: Pose, b_tform_c: Pose) -> Pose:
    """``a_tform_c`` from ``a_tform_b`` and ``b_tform_c``."""
    return from_matrix(to_matrix(a_tform_b) @ to_matrix(b_tform_c))


def inverse(a_tform_b: Pose) -> Pose:
    """``b_tform_a``."""
    m = to_matrix(a_tform_b)
    inv = np.eye(4)
    inv[:3, :3] = m[:3, :3].T
    inv[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return from_matrix(inv)


def transform_points(a_tform_b: Pose, points_b: np.ndarray) -> np.ndarray:
    """(N, 3) points in frame b -> frame a (float64)."""
    m = to_matrix(a_tform_b)
    return np.asarray(points_b, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]
