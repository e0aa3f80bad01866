"""Input validation shared by the octree modules (raise typed errors, never mutate)."""

from __future__ import annotations

import numpy as np

from genmos.errors import (
    InvalidInputError,
    InvalidKeyError,
    InvalidPointCloudError,
    InvalidPoseError,
)

QUAT_TOL = 1e-3  # |‖q‖ - 1| allowed before a quaternion is rejected; accepted ones are renormalized
MAX_COORD_M = 1e6  # |coordinate| above this (1000 km) is a unit or frame error, not a place


def is_power_of_two(n: int) -> bool:
    return (
        isinstance(n, (int, np.integer))
        and not isinstance(n, bool)
        and n >= 1
        and (n & (n - 1)) == 0
    )


def quat_to_matrix(q, what: str = "quaternion") -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (x, y, z, w); InvalidPoseError if NaN/inf/not unit."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,):
        raise InvalidPoseError(f"{what} must have 4 entries (x, y, z, w), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InvalidPoseError(f"{what} has NaN/inf entries: {q.tolist()}")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > QUAT_TOL:
        raise InvalidPoseError(f"{what} is not unit length (norm {n:.6g}): {q.tolist()}")
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def check_pose7(pose7) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), R (3, 3)) of a world pose [x, y, z, qx, qy, qz, qw]; InvalidPoseError if bad."""
    p = np.asarray(pose7, dtype=np.float64)
    if p.shape != (7,):
        raise InvalidPoseError(
            f"pose must be [x, y, z, qx, qy, qz, qw] (7 numbers), got shape {p.shape}"
        )
    if not np.all(np.isfinite(p[:3])):
        raise InvalidPoseError(f"pose position has NaN/inf entries: {p[:3].tolist()}")
    if np.any(np.abs(p[:3]) > MAX_COORD_M):
        raise InvalidPoseError(
            f"pose position {p[:3].tolist()} is more than {MAX_COORD_M:g} m from the origin (wrong units?)"
        )
    return p[:3].copy(), quat_to_matrix(p[3:], "pose quaternion")


def check_vec3(v, what: str, positive: bool = False) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{what} must be 3 finite numbers, got {np.asarray(v).tolist()}")
    if positive and np.any(a <= 0):
        raise InvalidInputError(f"{what} entries must be > 0, got {a.tolist()}")
    return a


def check_points(points, what: str = "points") -> np.ndarray:
    """(N, 3) float64 array (N may be 0); InvalidInputError on wrong shape."""
    a = np.asarray(points)
    if a.ndim == 1 and a.shape[0] == 3:
        a = a.reshape(1, 3)
    if a.ndim != 2 or a.shape[1] != 3 or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise InvalidInputError(f"{what} must be a numeric (N, 3) array, got shape {a.shape}")
    return a.astype(np.float64, copy=False)


def check_cloud(points) -> np.ndarray:
    """Finite (M, 3) float64 points of a cloud; InvalidPointCloudError if empty, misshaped or all non-finite."""
    a = np.asarray(points)
    if a.ndim != 2 or a.shape[1] != 3 or not np.issubdtype(a.dtype, np.number):
        raise InvalidPointCloudError(
            f"point cloud must be a numeric (N, 3) array, got shape {a.shape}"
        )
    if a.shape[0] == 0:
        raise InvalidPointCloudError("point cloud is empty")
    a = a.astype(np.float64, copy=False)
    ok = np.isfinite(a).all(axis=1)
    if not ok.any():
        raise InvalidPointCloudError(
            f"point cloud has no finite point (all {a.shape[0]} are NaN/inf)"
        )
    return a if ok.all() else a[ok]


def check_keys(keys, size: int, what: str = "keys") -> np.ndarray:
    """(N, 3) int64 keys in [0, size); a single (3,) key becomes (1, 3). InvalidKeyError if out of range."""
    k = np.asarray(keys)
    if k.ndim == 1 and k.shape[0] == 3:
        k = k.reshape(1, 3)
    if k.ndim != 2 or k.shape[1] != 3:
        raise InvalidInputError(f"{what} must be an (N, 3) integer array, got shape {k.shape}")
    if k.size and not np.issubdtype(k.dtype, np.integer):
        raise InvalidInputError(f"{what} must have an integer dtype, got {k.dtype}")
    k = k.astype(np.int64, copy=False)
    if k.size and (k.min() < 0 or k.max() >= size):
        bad = k[((k < 0) | (k >= size)).any(axis=1)][0]
        raise InvalidKeyError(f"{what} out of range [0, {size}) at this level, e.g. {bad.tolist()}")
    return k
