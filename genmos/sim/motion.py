"""Collision-free motion of the simulated camera through a scene's ground-truth free space.

:class:`MotionPlanner` plans the path the robot actually drives, on the scene's own geometry
(obstacle boxes and the environment cloud; never the agent's occupancy):

- ``free`` base (a free-flying camera, an arm's workspace): 3D paths inside ``robot.reach``;
  every point of the path stays at least ``robot.clearance`` from every obstacle box.
- ``mobile`` base: 2D paths of the base on the floor inside the reach box's footprint, keeping
  ``base.radius + clearance`` from the footprint of every obstacle reaching into the base's height
  band ``(floor, height]``; the camera then rises or sinks along its mast to the goal height.

Free space is a grid of cells of edge ``robot.path_res`` over the reach box (3D, or its xy
footprint for a mobile base). A cell is free when its center lies outside every obstacle box grown
by the clearance (exact) and is not near the environment cloud: a grid cell holding a cloud point is
solid, and a cell whose center lies within the clearance (mobile: radius + clearance) of a solid
cell's box is blocked (Euclidean distance transform). Cells lie on the world lattice of edge
``path_res`` (like the agent's voxels), so a view node at a free voxel's center is a free cell. Grid edges join the 26 (3D) or 8 (2D) neighbours; an edge is
kept only if its segment misses every grown box (exact slab test), so a thin board cannot be
tunnelled. The shortest grid path (Dijkstra, ``scipy.sparse.csgraph``) is then shortened by
string pulling with exact segment checks, so lengths are those of straight segments through free
space, not of grid staircases. A straight move that is already collision-free skips the graph.
Targets are not obstacles (they are small). Goals in a grown obstacle or with no grid path are
unreachable.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from genmos.sim.scene import Scene

_CHUNK = 65536


@dataclass(frozen=True)
class Path:
    """A planned motion: ``points`` (K, 3) world positions from start to goal; ``length_m`` along them."""

    points: np.ndarray
    length_m: float


def _segments_hit_boxes(a: np.ndarray, b: np.ndarray, bmin: np.ndarray, bmax: np.ndarray) -> np.ndarray:
    """(S,) True where segment a[s] -> b[s] meets any box (closed) of (B, D) bmin / bmax: slab test with
    t in [0, 1], over only the (segment, box) pairs whose bounding boxes overlap."""
    out = np.zeros(len(a), dtype=bool)
    if len(bmin) == 0 or len(a) == 0:
        return out
    for s in range(0, len(a), _CHUNK):
        aa, bb = a[s:s + _CHUNK], b[s:s + _CHUNK]
        lo, hi = np.minimum(aa, bb), np.maximum(aa, bb)
        cand = ((lo[:, None, :] <= bmax[None]) & (hi[:, None, :] >= bmin[None])).all(axis=2)
        si, bi = np.nonzero(cand)
        if len(si) == 0:
            continue
        o, d = aa[si], bb[si] - aa[si]
        par = np.abs(d) < 1e-12
        safe = np.where(par, 1.0, d)
        t1 = (bmin[bi] - o) / safe
        t2 = (bmax[bi] - o) / safe
        inside = (o >= bmin[bi]) & (o <= bmax[bi])
        t_lo = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)).max(axis=1)
        t_hi = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)).min(axis=1)
        hit = (t_lo <= t_hi) & (t_hi >= 0.0) & (t_lo <= 1.0)
        np.logical_or.at(out, si[hit] + s, True)
    return out


class MotionPlanner:
    """Paths for one scene's camera (see the module doc). ``plan(start, goal)`` -> Path or None."""

    def __init__(self, scene: Scene, env_points: np.ndarray | None = None):
        self.scene = scene
        self.mobile = scene.base.type == "mobile"
        self.dim = 2 if self.mobile else 3
        d = self.dim
        self.h = float(scene.path_res)
        c = float(scene.clearance)
        self.lo = np.asarray(scene.reach_min, dtype=np.float64)[:d]
        self.hi = np.asarray(scene.reach_max, dtype=np.float64)[:d]
        bmin, bmax = scene.obstacle_arrays()
        slack = 1e-6  # exactly the clearance away is allowed
        if self.mobile:
            band = (bmax[:, 2] > scene.base.floor + 1e-6) & (bmin[:, 2] < scene.base.height)
            grow = scene.base.radius + c - slack
            self.box_min, self.box_max = bmin[band, :2] - grow, bmax[band, :2] + grow
        else:
            grow = c - slack if c > 0 else 0.0
            self.box_min, self.box_max = bmin - grow, bmax + grow
        # the grid: cells of edge h on the world lattice (multiples of h, like the agent's voxels), covering
        # the reach box (footprint); only cells whose centers lie in it are usable
        self.origin = np.floor(self.lo / self.h + 1e-9) * self.h
        self.shape = np.maximum(np.ceil((self.hi - self.origin) / self.h - 1e-9).astype(int), 1)
        idx = np.indices(tuple(self.shape)).reshape(d, -1).T
        self.centers = self.origin + (idx + 0.5) * self.h
        free = ((self.centers >= self.lo - 1e-9) & (self.centers <= self.hi + 1e-9)).all(axis=1)
        free &= ~self._in_boxes(self.centers)
        self.env_blocked = np.zeros(tuple(self.shape), dtype=bool)
        if env_points is not None and len(env_points):
            pts = np.asarray(env_points, dtype=np.float64)
            if self.mobile:
                pts = pts[(pts[:, 2] > scene.base.floor + 0.05) & (pts[:, 2] <= scene.base.height)][:, :2]
            k = np.floor((pts - self.origin) / self.h).astype(np.int64)
            k = k[((k >= 0) & (k < self.shape)).all(axis=1)]
            occ = np.zeros(tuple(self.shape), dtype=bool)
            occ[tuple(k.T)] = True
            if occ.any():
                # an environment voxel is a solid cell: blocked within ``grow`` of its box (distance from a
                # cell center to the nearest occupied cell's center, minus half a cell)
                grow = scene.base.radius + c if self.mobile else c
                dist = ndimage.distance_transform_edt(~occ) * self.h - self.h / 2
                self.env_blocked = occ | (dist < grow - 1e-9)
            free &= ~self.env_blocked.reshape(-1)
        self.free = free
        self._graph = self._build_graph()

    # ------------------------------------------------------------------ free space
    def _in_boxes(self, pts: np.ndarray) -> np.ndarray:
        if len(self.box_min) == 0:
            return np.zeros(len(pts), dtype=bool)
        out = np.zeros(len(pts), dtype=bool)
        for s in range(0, len(pts), _CHUNK):
            p = pts[s:s + _CHUNK, None, :]
            out[s:s + _CHUNK] = ((p > self.box_min[None]) & (p < self.box_max[None])).all(axis=2).any(axis=1)
        return out

    def _env_hit(self, pts: np.ndarray) -> np.ndarray:
        k = np.floor((pts - self.origin) / self.h).astype(np.int64)
        k = np.clip(k, 0, self.shape - 1)
        return self.env_blocked[tuple(k.T)]

    def is_free(self, position) -> bool:
        """True when the camera (mobile: its base, by xy) may stand at ``position``."""
        p = np.asarray(position, dtype=np.float64)[None, :self.dim]
        return not (self._in_boxes(p)[0] or self._env_hit(p)[0])

    def segments_clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(S,) True where the straight segment a[s] -> b[s] stays in free space (exact for boxes; the
        environment grid sampled every path_res / 4)."""
        a = np.atleast_2d(a)[:, :self.dim]
        b = np.atleast_2d(b)[:, :self.dim]
        ok = ~_segments_hit_boxes(a, b, self.box_min, self.box_max)
        if self.env_blocked.any() and ok.any():
            i = np.flatnonzero(ok)
            n = int(np.ceil(np.linalg.norm(b[i] - a[i], axis=1).max() / (self.h / 4))) + 1
            t = np.linspace(0.0, 1.0, n + 1)
            p = a[i, None, :] + t[None, :, None] * (b[i] - a[i])[:, None, :]
            hit = self._env_hit(p.reshape(-1, self.dim)).reshape(len(i), -1).any(axis=1)
            ok[i] = ~hit
        return ok

    def _build_graph(self):
        d = self.dim
        shape = tuple(self.shape)
        n = int(np.prod(shape))
        flat = np.arange(n).reshape(shape)
        offsets = [o for o in np.ndindex(*(3,) * d) if o > (1,) * d]  # half of the 3^d - 1 neighbours
        rows, cols, w = [], [], []
        for off in offsets:
            o = np.asarray(off) - 1
            src = tuple(slice(max(0, -x), s - max(0, x)) for x, s in zip(o, shape))
            dst = tuple(slice(max(0, x), s - max(0, -x) if x < 0 else s) for x, s in zip(o, shape))
            a = flat[src].ravel()
            b = flat[dst].ravel()
            keep = self.free[a] & self.free[b]
            a, b = a[keep], b[keep]
            if len(a):
                clear = ~_segments_hit_boxes(self.centers[a], self.centers[b], self.box_min, self.box_max)
                a, b = a[clear], b[clear]
            rows.append(a)
            cols.append(b)
            w.append(np.full(len(a), self.h * float(np.linalg.norm(o))))
        r, cidx, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
        return coo_matrix((ww, (r, cidx)), shape=(n, n)).tocsr()

    # ------------------------------------------------------------------ planning
    def _attach(self, p: np.ndarray, check: bool) -> int | None:
        """The nearest free cell of the 3^d block around ``p`` joined to it by a clear segment (any free
        cell of that block without ``check``), or None."""
        k = np.floor((p - self.origin) / self.h).astype(np.int64)
        block = np.stack(np.meshgrid(*[np.arange(x - 1, x + 2) for x in k], indexing="ij"), -1).reshape(-1, self.dim)
        block = block[((block >= 0) & (block < self.shape)).all(axis=1)]
        if len(block) == 0:
            return None
        cells = np.ravel_multi_index(tuple(block.T), tuple(self.shape))
        cells = cells[self.free[cells]]
        if len(cells) == 0:
            return None
        if check:
            cells = cells[self.segments_clear(np.repeat(p[None], len(cells), 0), self.centers[cells])]
            if len(cells) == 0:
                return None
        return int(cells[np.argmin(np.linalg.norm(self.centers[cells] - p, axis=1))])

    def _pull(self, pts: np.ndarray) -> np.ndarray:
        """String pulling: from each kept waypoint jump to the farthest later one reachable straight."""
        out = [pts[0]]
        i, n = 0, len(pts)
        while i < n - 1:
            j = np.arange(i + 1, n)
            ok = self.segments_clear(np.repeat(pts[i][None], len(j), 0), pts[j])
            i = int(j[ok].max()) if ok.any() else i + 1
            out.append(pts[i])
        return np.asarray(out)

    def plan(self, start, goal) -> Path | None:
        """The collision-free path from ``start`` to ``goal`` (world (3,) positions), or None when the goal
        is in an obstacle (grown by the clearance) or no path exists. A mobile base drives in xy, then
        moves the camera vertically: its length adds ``|dz|``."""
        s3 = np.asarray(start, dtype=np.float64)
        g3 = np.asarray(goal, dtype=np.float64)
        s, g = s3[:self.dim], g3[:self.dim]
        if not self.is_free(g):
            return None
        if self.segments_clear(s[None], g[None])[0] or np.allclose(s, g):
            pts2 = np.stack([s, g])
        else:
            # a start inside the grown obstacles (e.g. the scene's start pose) may leave to a free neighbour
            a = self._attach(s, check=self.is_free(s))
            b = self._attach(g, check=True)
            if a is None or b is None:
                return None
            dist, pred = dijkstra(self._graph, directed=False, indices=a, return_predecessors=True)
            if not np.isfinite(dist[b]):
                return None
            chain = [b]
            while chain[-1] != a:
                chain.append(int(pred[chain[-1]]))
            pts2 = np.vstack([s[None], self.centers[chain[::-1]], g[None]])
            pts2 = self._pull(pts2)
        if self.mobile:
            pts = np.column_stack([pts2, np.full(len(pts2), s3[2])])
            pts = np.vstack([pts, g3[None]])
        else:
            pts = pts2
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        return Path(pts, length)


@functools.lru_cache(maxsize=16)
def planner_for(scene: Scene) -> MotionPlanner:
    """The scene's MotionPlanner, built once per process and scene (it does not depend on where the
    targets are): the environment cloud as loaded, obstacle boxes, base, clearance, grid."""
    return MotionPlanner(scene, scene.environment_cloud)

