"""Camera goals -> end-effector goals, and the thesis' two move work-arounds (both off by default).

- Mount: ``world_tform_ee = world_tform_optical @ inverse(ee_tform_optical)`` where the optical
  frame (Viam's camera frame: +z out of the lens) is GenMOS's camera pose turned by
  :func:`genmos.client.geometry.camera_to_optical`.
- Snapping: the planned viewpoint is replaced by the nearest (by position, ties by rotation
  angle) of a configured set of viewpoints known to be reachable.
- Levelling: after a move, the wrist joint turns the flange about the end-effector z axis by
  the angle that puts the camera's up axis highest (image rows horizontal), as the thesis did
  by "commanding the last joint to offset the end effector's rotation around the wrist".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from genmos_clients.ur5e.conversions import compose, inverse

from genmos.client.geometry import camera_to_optical, optical_to_camera, quat_to_matrix
from genmos.client.types import Pose


def camera_from_ee(world_tform_ee: Pose, ee_tform_optical: Pose) -> Pose:
    """GenMOS camera pose (+x forward) of a camera mounted at ``ee_tform_optical``."""
    return optical_to_camera(compose(world_tform_ee, ee_tform_optical))


def ee_goal(camera_goal: Pose, ee_tform_optical: Pose) -> Pose:
    """The end-effector pose that puts the camera (GenMOS convention) at ``camera_goal``."""
    return compose(camera_to_optical(camera_goal), inverse(ee_tform_optical))


def snap_to_viewpoint(goal: Pose, viewpoints: Sequence[Pose]) -> tuple[int, Pose]:
    """(index, pose) of the viewpoint nearest ``goal``: smallest position distance, then rotation angle."""
    if not viewpoints:
        raise ValueError("no viewpoints to snap to")
    pos = np.array([v.position for v in viewpoints], dtype=np.float64)
    dist = np.round(np.linalg.norm(pos - np.asarray(goal.position), axis=1), 9)
    q = np.array([v.orientation for v in viewpoints], dtype=np.float64)
    ang = 2.0 * np.arccos(np.clip(np.abs(q @ np.asarray(goal.orientation, dtype=np.float64)), 0.0, 1.0))
    i = int(np.lexsort((ang, dist))[0])
    return i, viewpoints[i]


def level_angle(world_tform_ee: Pose, ee_tform_optical: Pose) -> float | None:
    """Rotation (rad, about the end-effector +z) that makes the camera image level, or None.

    Level = the camera's up axis (GenMOS camera +z, optical -y) as high as possible in the
    world. None when every wrist angle is equally level (the up axis stays horizontal,
    e.g. a camera looking straight down along the wrist axis).
    """
    r_ee = quat_to_matrix(world_tform_ee.orientation)
    up_ee = -quat_to_matrix(ee_tform_optical.orientation)[:, 1]   # optical -y in the ee frame
    a = r_ee[2, :]                                                # world z of each ee axis
    # world z of Rz(d) @ up_ee = A cos d + B sin d + C
    A = a[0] * up_ee[0] + a[1] * up_ee[1]
    B = a[1] * up_ee[0] - a[0] * up_ee[1]
    if np.hypot(A, B) < 1e-6:
        return None
    return float(np.arctan2(B, A))
