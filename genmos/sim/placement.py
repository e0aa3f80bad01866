"""True object positions of one trial: ``place_objects(scene, seed, trial)``.

``position`` / ``positions`` are fixed; ``place: surface`` is uniform over the support area and
``place: free`` uniform over the free space (docs/simulator.md, "Placement").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # genmos.sim.scene re-exports place_objects: no import cycle at load time
    from genmos.sim.scene import Scene


def _support_surfaces(scene: Scene) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Horizontal support rectangles (xy min, xy max, top z): obstacle tops inside the region, plus the
    region's bottom face unless an obstacle (a floor box) covers the region's whole footprint."""
    rmin, rmax = scene.region_min, scene.region_max
    out = []
    floor_covered = False
    for ob in scene.obstacles:
        lo = np.maximum(np.asarray(ob.min[:2]), rmin[:2])
        hi = np.minimum(np.asarray(ob.max[:2]), rmax[:2])
        z = float(ob.max[2])
        if np.any(hi <= lo) or not (rmin[2] - 1e-6 <= z < rmax[2]):
            continue
        if np.all(lo <= rmin[:2] + 1e-6) and np.all(hi >= rmax[:2] - 1e-6):
            floor_covered = True
        out.append((lo, hi, z))
    if not floor_covered:
        out.append((rmin[:2].copy(), rmax[:2].copy(), float(rmin[2])))
    return out


def _boxes_overlap(cmin: np.ndarray, cmax: np.ndarray, bmin: np.ndarray, bmax: np.ndarray) -> np.ndarray:
    """(C,) True where candidate box c overlaps any box b with positive volume (touching is not overlap)."""
    if len(bmin) == 0:
        return np.zeros(len(cmin), dtype=bool)
    ov = (cmin[:, None, :] < bmax[None, :, :] - 1e-6) & (cmax[:, None, :] > bmin[None, :, :] + 1e-6)
    return ov.all(axis=2).any(axis=1)


def _boxes_hold_points(cmin: np.ndarray, cmax: np.ndarray, pts: np.ndarray | None) -> np.ndarray:
    """(C,) True where candidate box c holds a point of ``pts`` (sorted by x) strictly inside."""
    out = np.zeros(len(cmin), dtype=bool)
    if pts is None or len(pts) == 0:
        return out
    lo = np.searchsorted(pts[:, 0], cmin[:, 0] + 1e-6, side="left")
    hi = np.searchsorted(pts[:, 0], cmax[:, 0] - 1e-6, side="right")
    for c in np.flatnonzero(hi > lo):  # per candidate box (<= 256), vectorized over its x slice
        seg = pts[lo[c]:hi[c], 1:]
        out[c] = ((seg > cmin[c, 1:] + 1e-6) & (seg < cmax[c, 1:] - 1e-6)).all(axis=1).any()
    return out


def place_objects(scene: Scene, seed: int, trial: int = 0) -> dict[str, np.ndarray]:
    """True (3,) center of every object for one trial.

    ``position``: fixed; ``positions``: entry ``trial`` mod len; ``place``: drawn from
    ``numpy.random.default_rng(seed)``: ``surface`` = uniform over the support area (a surface
    chosen with probability proportional to its area - obstacle tops in the region and the
    floor - then a uniform spot on it) where the object rests without overlapping obstacles or
    earlier objects (rejection sampling); ``free`` = uniform in the region without overlap.
    With an ``environment_cloud`` a drawn spot must also hold no cloud point (free space of the map).
    Raises SceneError if no valid spot is found.
    """
    rng = np.random.default_rng(seed)
    bmin, bmax = scene.obstacle_arrays()
    rmin, rmax = scene.region_min, scene.region_max
    placed_min: list[np.ndarray] = []
    placed_max: list[np.ndarray] = []
    out: dict[str, np.ndarray] = {}
    surfaces = _support_surfaces(scene)
    cloud = None
    if scene.environment_cloud is not None:
        cloud = np.asarray(scene.environment_cloud, dtype=np.float64)
        cloud = cloud[np.argsort(cloud[:, 0], kind="stable")]
    # uniform over the support area that can hold the object: each surface weighted by its usable area
    usable = np.array([np.prod(np.clip(hi - lo, 0.0, None)) for lo, hi, _ in surfaces])
    weights = usable / usable.sum() if usable.sum() > 0 else None
    for ob in scene.objects:
        half = 0.5 * np.asarray(ob.size)
        if ob.position is not None:
            c = np.asarray(ob.position, dtype=np.float64)
        elif ob.positions is not None:
            c = np.asarray(ob.positions[trial % len(ob.positions)], dtype=np.float64)
        else:
            c = None
            for _ in range(50):
                n = 256
                if ob.place == "surface":
                    idx = rng.choice(len(surfaces), size=n, p=weights)
                    lo = np.array([surfaces[i][0] for i in idx]) + half[:2]
                    hi = np.array([surfaces[i][1] for i in idx]) - half[:2]
                    z = np.array([surfaces[i][2] for i in idx]) + half[2]
                    xy = lo + rng.random((n, 2)) * (hi - lo)
                    cand = np.column_stack([xy, z])
                    ok = (hi > lo).all(axis=1)
                else:
                    cand = rmin + half + rng.random((n, 3)) * (rmax - rmin - 2 * half)
                    ok = np.ones(n, dtype=bool)
                ok &= ((cand - half) >= rmin - 1e-9).all(axis=1) & ((cand + half) <= rmax + 1e-9).all(axis=1)
                ok &= ~_boxes_overlap(cand - half, cand + half, bmin, bmax)
                if placed_min:
                    ok &= ~_boxes_overlap(cand - half, cand + half, np.array(placed_min), np.array(placed_max))
                if cloud is not None and ok.any():
                    idx = np.flatnonzero(ok)
                    ok[idx] = ~_boxes_hold_points(cand[idx] - half, cand[idx] + half, cloud)
                if ok.any():
                    c = cand[np.argmax(ok)]
                    break
            if c is None:
                from genmos.sim.scene import SceneError

                raise SceneError(f"{scene.name}: objects.{ob.id}: no free spot found for place '{ob.place}'")
        placed_min.append(c - half)
        placed_max.append(c + half)
        out[ob.id] = c
    return out
