"""Occupancy octree of the search region, built from world-frame point clouds.

A dense numpy grid at the region's ground resolution with three distinct
states per cell: OCCUPIED (a point fell in it, or the fill below an obstacle
when ``fill_below``), FREE (a sensor ray passed through it and it is not
occupied) and UNKNOWN (neither). Coarse levels are max-pooled ("any
occupied below"). open3d is used only to read .ply/.pcd files, voxel
downsampling and outlier removal, and for the ray-casting scene of the
occupied voxels (genmos.octree.camera).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import ndimage

from genmos.errors import InvalidInputError, InvalidPointCloudError
from genmos.octree._checks import check_cloud, check_keys, check_points, check_vec3
from genmos.octree.belief import _unique
from genmos.octree.region import SearchRegion

UNKNOWN = 0
FREE = 1
OCCUPIED = 2


def load_point_cloud(
    path, voxel_size: float | None = None, remove_outliers: bool = False
) -> np.ndarray:
    """Read a point cloud file (.npy (N, 3), .ply, .pcd) as a float32 (N, 3) array, world frame as stored.

    Optional open3d voxel downsampling (``voxel_size`` m) and statistical outlier
    removal (20 neighbors, 2 std). Raises InvalidPointCloudError if the file is
    missing, unreadable, of another type, or holds no finite point.
    """
    path = Path(path)
    if not path.is_file():
        raise InvalidPointCloudError(f"point cloud file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            pts = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise InvalidPointCloudError(f"cannot read {path}: {e}") from None
    elif suffix in (".ply", ".pcd"):
        import open3d as o3d

        pcd = o3d.io.read_point_cloud(str(path))
        pts = np.asarray(pcd.points)
    else:
        raise InvalidPointCloudError(
            f"unsupported point cloud file type {suffix!r} (use .npy, .ply or .pcd)"
        )
    pts = check_cloud(pts)
    if voxel_size is not None or remove_outliers:
        pts = filter_cloud(pts, voxel_size=voxel_size, remove_outliers=remove_outliers)
    return pts.astype(np.float32)


def filter_cloud(
    points, voxel_size: float | None = None, remove_outliers: bool = False
) -> np.ndarray:
    """open3d voxel downsampling (one averaged point per ``voxel_size`` cube) and/or statistical outlier removal."""
    import open3d as o3d

    pts = check_cloud(points)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if voxel_size is not None:
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise InvalidInputError(f"voxel_size must be > 0, got {voxel_size}")
        pcd = pcd.voxel_down_sample(float(voxel_size))
    if remove_outliers and len(pcd.points) > 20:
        pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=20, std_ratio=2.0)
    return np.asarray(pcd.points)


class OccupancyOctree:
    """Occupancy grid (S, S, S) of a :class:`SearchRegion`, with coarse "any occupied" levels.

    Args:
        region: the search region (its grid is this grid).
        fill_below: if True, every cell below an occupied cell in the same grid
            column (grid -z, down to k = 0) also counts as occupied ("solid"):
            for ``state``, ``occupied_at``, ``is_free`` and the occupancy prior
            (the search space under tables). Fill cells do not occlude the camera.
        inflation: obstacle inflation radius, m, for ``is_free`` (collision checks).

    ``occupied`` holds the cells hit by points (surfaces; these occlude);
    ``solid`` is ``occupied`` plus the fill. Clouds merge by logical or: a cell
    once occupied stays occupied. ``version`` is bumped whenever any state changes.
    """

    def __init__(self, region: SearchRegion, fill_below: bool = False, inflation: float = 0.0):
        if not (np.isfinite(inflation) and inflation >= 0):
            raise InvalidInputError(f"inflation must be a finite number >= 0, got {inflation}")
        self.region = region
        self.fill_below = bool(fill_below)
        self.inflation = float(inflation)
        S = region.octree_size
        self.occupied = np.zeros((S, S, S), dtype=bool)
        self._seen_free = np.zeros((S, S, S), dtype=bool)
        self.version = 0
        self._cache: dict = {}

    # --- building -----------------------------------------------------------
    def insert_point_cloud(self, points_world, sensor_origin=None) -> int:
        """Merge an (N, 3) world-frame cloud; returns how many of its points fell inside G*.

        Non-finite points and points outside the region are dropped. With
        ``sensor_origin`` (world (3,)), the cells on the ray from the origin to
        each newly hit voxel's center (excluded) become FREE unless occupied.
        Raises InvalidPointCloudError (empty / all NaN / bad shape) or
        InvalidInputError (bad origin) before changing anything.
        """
        pts = check_cloud(points_world)
        origin = None if sensor_origin is None else check_vec3(sensor_origin, "sensor_origin")
        _, lin, inside = self.region._keys_t(pts)
        lin = lin[inside]
        occ = self.occupied.reshape(-1)
        changed = not occ[lin].all()
        occ[lin] = True
        if origin is not None and lin.size:
            changed |= self._carve_free(origin, _unique(lin))
        if changed:
            self.version += 1
            self._cache.clear()
        return int(lin.size)

    def _carve_free(self, origin: np.ndarray, lin: np.ndarray) -> bool:
        """Mark cells crossed by rays origin -> voxel centers as seen free (vectorized half-cell march)."""
        S = self.region.octree_size
        o = self.region.world_to_grid_coords(origin[None])[0]
        ends = np.stack(np.unravel_index(lin, (S, S, S)), axis=1) + 0.5
        d = ends - o
        length = np.linalg.norm(d, axis=1)
        steps = int(np.ceil(length.max() * 2.0)) + 1
        t = np.arange(steps) / (steps - 1)  # (T,) fractions along every ray
        before = 1.0 - 0.5 / np.maximum(
            length, 1e-9
        )  # stop half a cell before the end cell's center
        chunk = max(1, 2_000_000 // steps)
        found = []
        for a in range(0, lin.size, chunk):
            pts = o + t[None, :, None] * d[a : a + chunk, None, :]  # (R, T, 3)
            ok = (t[None, :] <= before[a : a + chunk, None]) & ((pts >= 0) & (pts < S)).all(axis=2)
            kk = np.floor(pts[ok]).astype(np.int64)
            found.append(_unique((kk[:, 0] * S + kk[:, 1]) * S + kk[:, 2]))
        fl = _unique(np.concatenate(found))
        seen = self._seen_free.reshape(-1)
        changed = not seen[fl].all()
        seen[fl] = True
        return changed

    # --- derived grids (cached per version) ---------------------------------
    @property
    def solid(self) -> np.ndarray:
        """bool (S, S, S): occupied cells plus, with ``fill_below``, every cell below one (read-only)."""
        if "solid" not in self._cache:
            if self.fill_below:
                # cell k is filled iff some cell at k' >= k in its column is occupied
                s = np.flip(
                    np.logical_or.accumulate(np.flip(self.occupied, axis=2), axis=2), axis=2
                )
            else:
                s = self.occupied.copy()
            s.setflags(write=False)
            self._cache["solid"] = s
        return self._cache["solid"]

    def inflated(self) -> np.ndarray:
        """bool (S, S, S): ``solid`` dilated by a ball of radius ``inflation / res`` cells (cached)."""
        if "inflated" not in self._cache:
            r = self.inflation / self.region.res
            s = self.solid
            if r >= 1.0 and s.any():
                # a cell is inflated when some solid cell's centre is within r cells of its centre
                # (dilation by the ball |g| <= r, via the exact Euclidean distance transform)
                d = ndimage.distance_transform_edt(~s)
                s = d * d <= r * r + 1e-9
            self._cache["inflated"] = s
        return self._cache["inflated"]

    def _pyramid(self) -> list[np.ndarray]:
        if "pyramid" not in self._cache:
            levels = [self.solid]
            for _ in range(self.region.max_level):
                a = levels[-1]
                s = a.shape[0] // 2
                levels.append(a.reshape(s, 2, s, 2, s, 2).any(axis=(1, 3, 5)))
            self._cache["pyramid"] = levels
        return self._cache["pyramid"]

    # --- queries ------------------------------------------------------------
    @property
    def num_occupied(self) -> int:
        return int(self.occupied.sum())

    def state(self, keys) -> np.ndarray:
        """int8 (N,) state of ground ``keys``: OCCUPIED (solid), FREE (seen free) or UNKNOWN."""
        k = check_keys(keys, self.region.octree_size)
        i, j, l = k[:, 0], k[:, 1], k[:, 2]
        out = np.where(self._seen_free[i, j, l], FREE, UNKNOWN).astype(np.int8)
        out[self.solid[i, j, l]] = OCCUPIED
        return out

    def occupied_at(self, keys, level: int = 0) -> np.ndarray:
        """bool (N,): does the node at ``keys`` of ``level`` contain any solid ground cell."""
        self.region._check_level(level)
        k = check_keys(keys, self.region.octree_size >> level)
        return self._pyramid()[level][k[:, 0], k[:, 1], k[:, 2]]

    def occupied_grid(self, level: int = 0) -> np.ndarray:
        """bool (s, s, s) "any solid cell below" grid of ``level`` (read-only, cached)."""
        self.region._check_level(level)
        return self._pyramid()[level]

    def is_free(self, points_world) -> np.ndarray:
        """bool (N,): point inside G* and its cell not in the inflated solid cells (NaN/outside -> False)."""
        p = check_points(points_world)
        _, lin, inside = self.region._keys_t(p)
        return inside & ~self.inflated().reshape(-1)[lin]

    def occupied_keys(self) -> np.ndarray:
        """(M, 3) int64 keys of the occupied (surface) cells."""
        return np.argwhere(self.occupied).astype(np.int64)

    def raycasting_scene(self):
        """(open3d RaycastingScene, voxel_of_triangle (T,) int64 linear keys) of the occupied cells.

        The mesh holds the exposed faces of the occupied voxel cubes in grid
        coordinates (cells); built once per ``version``. None if nothing is occupied.
        """
        if "scene" not in self._cache:
            self._cache["scene"] = _build_scene(self.occupied)
        return self._cache["scene"]

    def copy(self) -> OccupancyOctree:
        other = OccupancyOctree(self.region, self.fill_below, self.inflation)
        other.occupied = self.occupied.copy()
        other._seen_free = self._seen_free.copy()
        other.version = self.version
        return other


# unit-cube faces: (axis, side) -> 4 corner offsets, counter-clockwise seen from outside
def _face_corners() -> dict:
    faces = {}
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for side in (0, 1):
            quad = []
            for cu, cv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                c = [0, 0, 0]
                c[axis], c[u], c[v] = side, cu, cv
                quad.append(c)
            if side == 0:
                quad = quad[::-1]
            faces[(axis, side)] = np.array(quad, dtype=np.float32)
    return faces


_FACES = _face_corners()


def _build_scene(occupied: np.ndarray):
    import open3d as o3d

    keys = np.argwhere(occupied)
    if keys.shape[0] == 0:
        return None
    S = occupied.shape[0]
    lin = (keys[:, 0] * S + keys[:, 1]) * S + keys[:, 2]
    flat = occupied.reshape(-1)
    verts, tris, owner = [], [], []
    nv = 0
    for (axis, side), quad in _FACES.items():
        step = 1 if side == 1 else -1
        nb = keys[:, axis] + step
        inner = (nb >= 0) & (nb < S)
        blocked = np.zeros(keys.shape[0], dtype=bool)
        stride = S ** (2 - axis)
        blocked[inner] = flat[lin[inner] + step * stride]
        k = keys[~blocked].astype(np.float32)  # faces with a free (or outside) neighbor are exposed
        m = k.shape[0]
        if m == 0:
            continue
        verts.append((k[:, None, :] + quad[None, :, :]).reshape(-1, 3))
        base = nv + 4 * np.arange(m, dtype=np.uint32)[:, None]
        t = np.concatenate(
            [base + np.array([0, 1, 2], np.uint32), base + np.array([0, 2, 3], np.uint32)], axis=1
        )
        tris.append(t.reshape(-1, 3))
        owner.append(np.repeat(lin[~blocked], 2))
        nv += 4 * m
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.concatenate(verts)), o3d.core.Tensor(np.concatenate(tris))
    )
    return scene, np.concatenate(owner)
