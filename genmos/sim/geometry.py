"""Ground-truth geometry of the simulator (numpy only; independent of ``genmos.octree``).

Exact ray-box intersection (slab method, all rays x all boxes at once), the
camera frustum, a voxel grid of an environment cloud with a vectorized ray
march, and surface sampling of boxes. Camera convention: looks along its +x
axis, z up, y left; quaternions are (x, y, z, w).
"""

from __future__ import annotations

import numpy as np

_TINY = 1e-12


# --------------------------------------------------------------------------- rotations
def quat_to_matrix(q) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (x, y, z, w) (normalized first)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quat_from_yaw_pitch(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch), radians; positive pitch tilts +x down."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    return (float(-sy * sp), float(cy * sp), float(sy * cp), float(cy * cp))


def look_at_quat(eye, target) -> tuple[float, float, float, float]:
    """Quaternion pointing the camera +x axis from ``eye`` to ``target`` with no roll."""
    d = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    yaw = np.arctan2(d[1], d[0])
    pitch = -np.arctan2(d[2], np.hypot(d[0], d[1]))
    return quat_from_yaw_pitch(yaw, pitch)


def rotation_angle(q1, q2) -> float:
    """Angle (rad, in [0, pi]) of the rotation taking orientation q1 to q2."""
    a = np.asarray(q1, dtype=np.float64) / np.linalg.norm(q1)
    b = np.asarray(q2, dtype=np.float64) / np.linalg.norm(q2)
    return float(2.0 * np.arccos(np.clip(abs(np.dot(a, b)), 0.0, 1.0)))


# --------------------------------------------------------------------------- rays
def ray_box_entry(origins: np.ndarray, dirs: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """(R, B) ray parameter t >= 0 where ray r first meets box b (0 if it starts inside); inf if it misses.

    Rays are ``origins + t * dirs`` (dirs need not be unit; t is in units of |dir|).
    Slab method: for each axis the ray is inside the slab for t in [t_lo, t_hi];
    a zero direction component is inside for all t if the origin lies in the slab
    (closed), else never. Boxes are closed.
    """
    o = np.asarray(origins, dtype=np.float64)[:, None, :]
    d = np.asarray(dirs, dtype=np.float64)[:, None, :]
    bmin = np.asarray(box_min, dtype=np.float64)[None, :, :]
    bmax = np.asarray(box_max, dtype=np.float64)[None, :, :]
    parallel = np.abs(d) < _TINY
    safe = np.where(parallel, 1.0, d)
    t1 = (bmin - o) / safe
    t2 = (bmax - o) / safe
    lo = np.minimum(t1, t2)
    hi = np.maximum(t1, t2)
    inside_slab = (o >= bmin) & (o <= bmax)
    lo = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), lo)
    hi = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), hi)
    t_enter = lo.max(axis=2)
    t_exit = hi.min(axis=2)
    hit = (t_enter <= t_exit) & (t_exit >= 0)
    return np.where(hit, np.maximum(t_enter, 0.0), np.inf)


def first_box_hit(origins: np.ndarray, dirs: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
                  chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit per ray over all boxes: (t (R,), box index (R,), -1 and inf where none)."""
    n = len(origins)
    t = np.full(n, np.inf)
    idx = np.full(n, -1, dtype=np.int64)
    if len(box_min) == 0 or n == 0:
        return t, idx
    for s in range(0, n, chunk):
        te = ray_box_entry(origins[s:s + chunk], dirs[s:s + chunk], box_min, box_max)
        j = np.argmin(te, axis=1)
        tj = te[np.arange(len(te)), j]
        t[s:s + chunk] = tj
        idx[s:s + chunk] = np.where(np.isfinite(tj), j, -1)
    return t, idx


# --------------------------------------------------------------------------- camera
def in_frustum(points: np.ndarray, position, quat, fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """(N,) True where a world point lies in the camera frustum.

    Depth is the coordinate along the camera +x axis, in [near, far]; horizontally
    |y| <= depth * tan(fov/2), vertically |z| <= depth * tan(fov/2) / aspect.
    """
    p = np.atleast_2d(np.asarray(points, dtype=np.float64)) - np.asarray(position, dtype=np.float64)
    local = p @ quat_to_matrix(quat)  # rows: R^T p
    depth = local[:, 0]
    th = np.tan(np.radians(fov_deg) / 2.0)
    tv = th / aspect
    return (depth >= near) & (depth <= far) & (np.abs(local[:, 1]) <= depth * th + 1e-12) & (
        np.abs(local[:, 2]) <= depth * tv + 1e-12)


def frustum_rays(quat, fov_deg: float, aspect: float, width: int, height: int) -> np.ndarray:
    """(width * height, 3) world-frame ray directions through a pixel grid; each has unit depth (x-component 1 in the camera)."""
    th = np.tan(np.radians(fov_deg) / 2.0)
    tv = th / aspect
    u = np.linspace(-th, th, width)
    v = np.linspace(-tv, tv, height)
    uu, vv = np.meshgrid(u, v, indexing="xy")
    local = np.column_stack([np.ones(uu.size), uu.ravel(), vv.ravel()])
    return local @ quat_to_matrix(quat).T


# --------------------------------------------------------------------------- voxel grid
class VoxelGrid:
    """Dense occupancy grid of a point cloud: voxel ``key = floor((p - origin) / voxel)``, origin a multiple of voxel.

    ``march(origins, dirs, t_max)`` finds, per ray, the first t at which the ray is in an
    occupied voxel, by sampling every ``voxel / 4`` along the ray (an approximation that can
    miss only grazing corner cuts shorter than a quarter voxel).
    """

    def __init__(self, points: np.ndarray, voxel: float, pad: float = 0.0):
        pts = np.asarray(points, dtype=np.float64)
        self.voxel = float(voxel)
        # lattice aligned to multiples of ``voxel`` (like a grid anchored at the world origin)
        self.origin = (np.floor((pts.min(axis=0) - pad) / self.voxel) - 1) * self.voxel
        keys = np.floor((pts - self.origin) / self.voxel).astype(np.int64)
        self.shape = tuple(int(s) for s in keys.max(axis=0) + 2 + int(np.ceil(pad / voxel)))
        self.occupied = np.zeros(self.shape, dtype=bool)
        self.occupied[keys[:, 0], keys[:, 1], keys[:, 2]] = True

    def keys_of(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = np.floor((np.asarray(points, dtype=np.float64) - self.origin) / self.voxel).astype(np.int64)
        inside = ((k >= 0) & (k < np.asarray(self.shape))).all(axis=1)
        return k, inside

    def is_occupied(self, points: np.ndarray) -> np.ndarray:
        k, inside = self.keys_of(points)
        out = np.zeros(len(k), dtype=bool)
        ki = k[inside]
        out[inside] = self.occupied[ki[:, 0], ki[:, 1], ki[:, 2]]
        return out

    def centers(self) -> np.ndarray:
        """(M, 3) centers of the occupied voxels."""
        return (np.argwhere(self.occupied) + 0.5) * self.voxel + self.origin

    def march(self, origins: np.ndarray, dirs: np.ndarray, t_max: np.ndarray | float,
              ignore_min: np.ndarray | None = None, ignore_max: np.ndarray | None = None,
              chunk: int = 2048) -> np.ndarray:
        """(R,) first t in [0, t_max] where ray r is inside an occupied voxel (inf if none).

        dirs are unit vectors. Samples inside any of the ``ignore`` boxes (K, 3) do not count.
        """
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(dirs, dtype=np.float64)
        tm = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (len(o),))
        out = np.full(len(o), np.inf)
        step = self.voxel / 4.0
        shape = np.asarray(self.shape)
        for s in range(0, len(o), chunk):
            oo, dd, tt = o[s:s + chunk], d[s:s + chunk], tm[s:s + chunk]
            if len(oo) == 0:
                continue
            ts = np.arange(0.0, float(tt.max()) + step, step)
            p = oo[:, None, :] + ts[None, :, None] * dd[:, None, :]
            k = np.floor((p - self.origin) / self.voxel).astype(np.int64)
            inside = ((k >= 0) & (k < shape)).all(axis=2) & (ts[None, :] <= tt[:, None])
            kc = np.where(inside[..., None], k, 0)
            occ = self.occupied[kc[..., 0], kc[..., 1], kc[..., 2]] & inside
            if ignore_min is not None and len(ignore_min):
                ign = ((p[:, :, None, :] >= ignore_min[None, None]) & (p[:, :, None, :] <= ignore_max[None, None])
                       ).all(axis=3).any(axis=2)
                occ &= ~ign
            any_hit = occ.any(axis=1)
            first = np.argmax(occ, axis=1)
            out[s:s + chunk] = np.where(any_hit, ts[first], np.inf)
        return out


# --------------------------------------------------------------------------- surfaces
def box_surface_points(box_min: np.ndarray, box_max: np.ndarray, spacing: float) -> np.ndarray:
    """(N, 3) points on the six faces of each box on a grid of about ``spacing`` (faces' edges included)."""
    out = []
    for bmin, bmax in zip(np.atleast_2d(box_min), np.atleast_2d(box_max)):
        ext = bmax - bmin
        n = np.maximum(np.ceil(ext / spacing).astype(int), 1) + 1
        axes = [np.linspace(bmin[i], bmax[i], n[i]) for i in range(3)]
        for a in range(3):
            b, c = [i for i in range(3) if i != a]
            gb, gc = np.meshgrid(axes[b], axes[c], indexing="ij")
            for val in (bmin[a], bmax[a]):
                pts = np.empty((gb.size, 3))
                pts[:, a] = val
                pts[:, b] = gb.ravel()
                pts[:, c] = gc.ravel()
                out.append(pts)
    if not out:
        return np.zeros((0, 3))
    return np.concatenate(out)


def points_in_boxes(points: np.ndarray, box_min: np.ndarray, box_max: np.ndarray, strict: bool = False) -> np.ndarray:
    """(N,) True where a point is inside any box (closed, or open with ``strict``)."""
    if len(box_min) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    p = np.asarray(points)[:, None, :]
    if strict:
        m = (p > box_min[None] + 1e-9) & (p < box_max[None] - 1e-9)
    else:
        m = (p >= box_min[None]) & (p <= box_max[None])
    return m.all(axis=2).any(axis=1)
