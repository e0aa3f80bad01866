"""Camera frustum model with occlusion (thesis GenMOS "volumetric observation").

Convention: the camera looks along its own +x axis, z up, y to the left
(ROS body convention); identity orientation looks along world +x. In camera
coordinates (x forward, y left, z up) a point is inside the frustum iff

    near <= x <= far,   |y| <= x tan(h/2),   |z| <= x tan(v/2),

with h = ``fov_deg`` the horizontal field of view and tan(v/2) = tan(h/2) / aspect
(``aspect`` = image width / height). near and far are distances along the view axis, m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genmos.errors import InvalidInputError
from genmos.octree._checks import check_points, check_pose7
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.region import SearchRegion

_EMPTY = np.zeros((0, 3), dtype=np.int64)
_T_EPS = 1e-4  # a hit closer than (1 - eps) of the way to a voxel center blocks it


@dataclass(frozen=True)
class FrustumCamera:
    """Pinhole-like view frustum; immutable and hashable (equal cameras share visibility work).

    Raises InvalidInputError unless 0 < fov_deg < 180, aspect > 0, 0 <= near < far (finite).
    """

    fov_deg: float = 60.0
    aspect: float = 1.0
    near: float = 0.2
    far: float = 2.0

    def __post_init__(self) -> None:
        vals = (self.fov_deg, self.aspect, self.near, self.far)
        if not all(np.isfinite(v) for v in vals):
            raise InvalidInputError(f"camera parameters must be finite, got {vals}")
        if not (0 < self.fov_deg < 180):
            raise InvalidInputError(f"fov_deg must be in (0, 180), got {self.fov_deg}")
        if not self.aspect > 0:
            raise InvalidInputError(f"aspect must be > 0, got {self.aspect}")
        if not (0 <= self.near < self.far):
            raise InvalidInputError(f"need 0 <= near < far, got near={self.near}, far={self.far}")

    @property
    def tan_h(self) -> float:
        """tan of half the horizontal FOV."""
        return float(np.tan(np.radians(self.fov_deg) / 2.0))

    @property
    def tan_v(self) -> float:
        """tan of half the vertical FOV (= tan_h / aspect)."""
        return self.tan_h / self.aspect

    def in_frustum_camera(self, points_cam, scale: float = 1.0) -> np.ndarray:
        """bool (N,) for points in camera coordinates; ``scale`` = units per meter (1/res for cells)."""
        p = np.asarray(points_cam, dtype=np.float64)
        x = p[..., 0]
        return (
            (x >= self.near * scale)
            & (x <= self.far * scale)
            & (np.abs(p[..., 1]) <= x * self.tan_h)
            & (np.abs(p[..., 2]) <= x * self.tan_v)
        )

    def in_frustum_world(self, points_world, pose7) -> np.ndarray:
        """bool (N,): world points inside the frustum of the camera at world ``pose7`` (no occlusion)."""
        t, R = check_pose7(pose7)
        p = check_points(points_world)
        return self.in_frustum_camera((p - t) @ R)

    def in_frustum_grid(self, region: SearchRegion, coords, pose7) -> np.ndarray:
        """bool (N,): grid coordinates (cells; a key's center is key + 0.5) inside the frustum (no occlusion)."""
        pg, Rg = region.pose_world_to_grid(pose7)
        c = check_points(coords, "grid coords")
        return self.in_frustum_camera((c - pg) @ Rg, scale=1.0 / region.res)

    def corners_camera(self) -> np.ndarray:
        """(8, 3) frustum corners in camera coordinates, m (near plane first)."""
        out = []
        for d in (self.near, self.far):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    out.append((d, sy * d * self.tan_h, sz * d * self.tan_v))
        return np.array(out)

    def frustum_keys(self, region: SearchRegion, pose7) -> np.ndarray:
        """(M, 3) int64 ground keys in G* whose cell centers are inside the frustum.

        Every cell of the frustum's grid bounding box is tested (vectorized,
        separable over the three grid axes). Order: lexicographic (i, j, k).
        """
        pg, Rg = region.pose_world_to_grid(pose7)
        S = region.octree_size
        corners = pg + (self.corners_camera() / region.res) @ Rg.T
        lo = np.clip(np.floor(corners.min(axis=0)).astype(np.int64), 0, S)
        hi = np.clip(np.floor(corners.max(axis=0)).astype(np.int64) + 1, 0, S)
        if np.any(hi <= lo):
            return _EMPTY.copy()
        axes = [np.arange(lo[d], hi[d]) + 0.5 - pg[d] for d in range(3)]
        # q = Rg^T (c - pg), summed per grid axis: q = sum_d (c_d - pg_d) * Rg[d, :]
        q = (
            (axes[0][:, None] * Rg[0])[:, None, None, :]
            + (axes[1][:, None] * Rg[1])[None, :, None, :]
            + (axes[2][:, None] * Rg[2])[None, None, :, :]
        )
        inside = self.in_frustum_camera(q, scale=1.0 / region.res)
        inside &= region.region_mask()[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        return np.argwhere(inside).astype(np.int64) + lo

    def visible_keys(
        self, region: SearchRegion, occupancy: OccupancyOctree | None, pose7, occlusion: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """(visible (V, 3), occluded (U, 3)) int64 ground keys of the frustum (V + U = ``frustum_keys``).

        One ray per frustum voxel from the camera to the voxel center, cast
        against the exposed faces of the occupied voxels (open3d
        RaycastingScene, cached per occupancy version). A voxel is visible iff
        no occupied voxel other than itself is hit before its center; an
        occupied voxel is itself visible (its surface is seen), and the camera's
        own cell never occludes. Occluded voxels carry no information. ``occlusion=False`` or no occupancy: all visible.
        """
        keys = self.frustum_keys(region, pose7)
        if not occlusion or occupancy is None or keys.shape[0] == 0:
            return keys, _EMPTY.copy()
        built = occupancy.raycasting_scene()
        if built is None:
            return keys, _EMPTY.copy()
        import open3d as o3d

        scene, owner = built
        pg, _ = region.pose_world_to_grid(pose7)
        rays = np.empty((keys.shape[0], 6), dtype=np.float32)
        rays[:, :3] = pg
        rays[:, 3:] = keys + 0.5 - pg
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        blocked = t < 1.0 - _T_EPS
        if blocked.any():
            S = region.octree_size
            prim = hit["primitive_ids"].numpy()[blocked].astype(np.int64)
            lin = (keys[blocked, 0] * S + keys[blocked, 1]) * S + keys[blocked, 2]
            ck = np.floor(pg).astype(
                np.int64
            )  # the camera's own cell never occludes (e.g. robot points)
            cam_lin = (ck[0] * S + ck[1]) * S + ck[2] if ((ck >= 0) & (ck < S)).all() else -1
            hit_owner = owner[prim]
            from_cam = (hit_owner == cam_lin) & (hit_owner != lin)
            blocked[blocked] = (hit_owner != lin) & ~from_cam
            if from_cam.any():
                # the first hit is a face of the camera's own (occupied) cell: cast these rays again
                # from just past it, or everything behind that cell would count as visible
                idx = np.flatnonzero(t < 1.0 - _T_EPS)[from_cam]
                blocked[idx] = _blocked_past_cell(
                    scene, owner, rays[idx].astype(np.float64), t[idx].astype(np.float64),
                    lin[from_cam], cam_lin,
                )
        return keys[~blocked], keys[blocked]


def _blocked_past_cell(scene, owner, rays, t_hit, lin, cam_lin, max_iter: int = 4) -> np.ndarray:
    """bool (R,): rays (origin, origin -> voxel center) whose first hit ``t_hit`` is a face of the
    camera cell ``cam_lin``: are they blocked further on by an occupied voxel other than their own
    (``lin``) and the camera cell? Re-cast from just past each camera-cell face (a convex cell is left
    after at most two faces, e.g. a camera exactly on a cell face)."""
    import open3d as o3d

    out = np.zeros(rays.shape[0], dtype=bool)
    todo = np.arange(rays.shape[0])
    o, d, t = rays[:, :3].copy(), rays[:, 3:].copy(), t_hit.copy()
    center = o + d
    for _ in range(max_iter):
        o = o + (t + 1e-3 / np.linalg.norm(d, axis=1))[:, None] * d
        d_new = center - o
        ahead = (d_new * d).sum(axis=1) > 0  # the restart point is still before the voxel center
        todo, o, d, center, lin = todo[ahead], o[ahead], d_new[ahead], center[ahead], lin[ahead]
        if todo.size == 0:
            break
        r = np.empty((todo.size, 6), dtype=np.float32)
        r[:, :3], r[:, 3:] = o, d
        hit = scene.cast_rays(o3d.core.Tensor(r))
        t = hit["t_hit"].numpy().astype(np.float64)
        before = t < 1.0 - _T_EPS
        ow = np.full(todo.size, -2, dtype=np.int64)
        ow[before] = owner[hit["primitive_ids"].numpy()[before].astype(np.int64)]
        out[todo] = before & (ow != lin) & (ow != cam_lin)
        again = before & (ow == cam_lin)
        todo, o, d, center, lin, t = todo[again], o[again], d[again], center[again], lin[again], t[again]
        if todo.size == 0:
            break
    return out
