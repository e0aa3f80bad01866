"""The search region: a (possibly rotated) box in the world and the octree cube over it.

Grid frame (docs/architecture.md "Frames and conventions"): the cube of
``octree_size`` cells per side is centered on the region center and rotated
with the region; grid coordinates are in cells, the cube spans
``[0, S)^3`` and integer key ``(i, j, k)`` covers ``[i, i+1) x [j, j+1) x [k, k+1)``.
A node at level ``l`` covers ``(2^l)^3`` ground cells and has key ``ground_key >> l``.
"""

from __future__ import annotations

import numpy as np

from genmos.errors import InvalidInputError
from genmos.octree._checks import (
    check_keys,
    check_points,
    check_pose7,
    check_vec3,
    is_power_of_two,
    quat_to_matrix,
)

MAX_OCTREE_SIZE = 128


class SearchRegion:
    """Search region box (world frame) with its octree grid.

    Args:
        center: region center, world m (3,).
        region_size: box edge lengths (w, l, h) along the region's own axes, m.
        octree_size: cells per cube side S, a power of two in 2..128.
        res: edge of one ground cell, m (> 0).
        rotation: region orientation in the world, quaternion (x, y, z, w).

    G* (the search space) is the set of ground cells whose center lies inside
    the region box (half-open, ``-size/2 <= local < size/2``); when the box is
    larger than the cube (``S * res``) it is cut to the cube. A world point is
    *inside* iff its cell is in the cube and in G*; other points are reported
    as outside and never clipped into the grid.

    Raises InvalidInputError (bad size/res/center), InvalidPoseError (bad quaternion).
    """

    def __init__(
        self, center, region_size, octree_size: int, res: float, rotation=(0.0, 0.0, 0.0, 1.0)
    ):
        if not is_power_of_two(octree_size) or not (2 <= octree_size <= MAX_OCTREE_SIZE):
            raise InvalidInputError(
                f"octree_size must be a power of two in 2..{MAX_OCTREE_SIZE}, got {octree_size}"
            )
        if not (np.isfinite(res) and res > 0):
            raise InvalidInputError(f"res must be a finite number > 0, got {res}")
        self.center = check_vec3(center, "region center")
        self.region_size = check_vec3(region_size, "region_size", positive=True)
        self.rotation = np.asarray(rotation, dtype=np.float64)
        self.R = quat_to_matrix(self.rotation, "region rotation")  # world_tform_region rotation
        self.rotation = self.rotation / np.linalg.norm(self.rotation)
        self.octree_size = int(octree_size)
        self.res = float(res)
        self.max_level = self.octree_size.bit_length() - 1
        self._mask: np.ndarray | None = None

    def __repr__(self) -> str:
        return (
            f"SearchRegion(center={self.center.tolist()}, region_size={self.region_size.tolist()}, "
            f"octree_size={self.octree_size}, res={self.res}, rotation={self.rotation.tolist()})"
        )

    @property
    def size(self) -> int:
        """Alias of ``octree_size``."""
        return self.octree_size

    # --- conversions --------------------------------------------------------
    def world_to_grid_coords(self, points) -> np.ndarray:
        """(N, 3) float grid coordinates (cells) of world points (N, 3)."""
        return np.ascontiguousarray(self._grid_coords_t(check_points(points)).T)

    def grid_coords_to_world(self, coords) -> np.ndarray:
        """(N, 3) world points of grid coordinates (cells)."""
        c = check_points(coords, "grid coords")
        return ((c - self.octree_size / 2.0) * self.res) @ self.R.T + self.center

    def world_to_grid(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(keys int64 (N, 3), inside bool (N,)): ground cell of each world point.

        ``keys = floor(grid coords)``; rows where ``inside`` is False (outside the
        cube or G*, or non-finite) hold arbitrary values and must not be used.
        """
        k, _, inside = self._keys_t(check_points(points))
        return np.ascontiguousarray(k.T), inside

    def _grid_coords_t(self, p: np.ndarray) -> np.ndarray:
        """(3, N) grid coordinates of (N, 3) float64 world points (transposed: fast per-axis ops)."""
        Rs = self.R.T / self.res
        return Rs @ p.T + (self.octree_size / 2.0 - Rs @ self.center)[:, None]

    def _keys_t(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(keys (3, N) int64, linear index (N,), inside (N,)) of (N, 3) world points; lin is 0 where outside."""
        S = self.octree_size
        c = self._grid_coords_t(p)
        with np.errstate(invalid="ignore"):
            inside = (c >= 0).all(axis=0) & (c < S).all(axis=0)  # False for NaN
        np.floor(c, out=c)
        c[:, ~inside] = 0
        k = c.astype(np.int64)
        lin = (k[0] * S + k[1]) * S + k[2]
        inside &= self.region_mask().reshape(-1)[lin]
        return k, lin, inside

    def grid_to_world(self, keys, level: int = 0) -> np.ndarray:
        """(N, 3) world centers of the nodes at integer ``keys`` of ``level``."""
        self._check_level(level)
        k = check_keys(keys, self.octree_size >> level)
        return self.grid_coords_to_world((k + 0.5) * float(1 << level))

    def pose_world_to_grid(self, pose7) -> tuple[np.ndarray, np.ndarray]:
        """(position_grid (3,) in cells, R_grid (3, 3)) of a world pose [x, y, z, qx, qy, qz, qw].

        ``R_grid = R_region^T R_world``: its columns are the pose's axes in the grid frame.
        Raises InvalidPoseError on NaN/inf or a non-unit quaternion.
        """
        t, R = check_pose7(pose7)
        return self.world_to_grid_coords(t[None])[0], self.R.T @ R

    # --- search space -------------------------------------------------------
    def region_mask(self) -> np.ndarray:
        """G* as a bool (S, S, S) grid (read-only, cached)."""
        if self._mask is None:
            S = self.octree_size
            half = self.region_size / 2.0
            ax = (
                np.arange(S) + 0.5 - S / 2.0
            ) * self.res  # cell centers along a grid axis, region frame
            # cell centers are axis-aligned in the region frame, so the test is separable
            mx, my, mz = ((ax >= -half[d]) & (ax < half[d]) for d in range(3))
            m = mx[:, None, None] & my[None, :, None] & mz[None, None, :]
            m.setflags(write=False)
            self._mask = m
        return self._mask

    def _check_level(self, level: int) -> None:
        if not isinstance(level, (int, np.integer)) or not (0 <= level <= self.max_level):
            raise InvalidInputError(f"level must be an integer in 0..{self.max_level}, got {level}")
