"""The small hierarchical scene the hierarchical planner tests share, and a reference Dijkstra on
the floor grid: a 6 x 3 x 1.2 m region at 0.1 m (octree 16) with a wall at x = 0 and a doorway at
|y| < 0.45, two objects, 0.3 m global columns, six places 0.9 m apart."""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from genmos.config import load_agent_config

START = np.array([-2.0, -0.5, 0.9, 0.0, 0.0, 0.0, 1.0])


def hier_data(**h) -> dict:
    """The agent config as a mapping; ``h``: hierarchical.* keys over the scene's."""
    return {
        "objects": [{"id": "a", "size": 0.1}, {"id": "b", "size": 0.1}],
        "search": "hierarchical",
        "search_region": {"region_size": [6.0, 3.0, 1.2], "center": [0.0, 0.0, 0.55], "octree_size": 16,
                          "res": 0.1},
        "hierarchical": {"global_res": 0.3, "num_sims": 60, "num_places": 6, "place_sep": 0.9,
                         "camera_height": 0.9, **h},
        "detectors": {"a": {"far": 1.6, "true_positive": 0.9}, "b": {"far": 1.6, "true_positive": 0.9}},
        "planner": {"num_sims": 40},
    }


def hier_config(**h):
    return load_agent_config(hier_data(**h))


def floor_cloud() -> np.ndarray:
    """The floor of the region, points 0.1 m apart, 2 cm below z = 0."""
    xs, ys = np.meshgrid(np.arange(-3.0, 3.0, 0.1), np.arange(-1.5, 1.5, 0.1))
    return np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -0.02)], 1).astype(np.float32)


def wall_cloud() -> np.ndarray:
    """The floor and a wall at x = 0 with a doorway at |y| < 0.45."""
    wy, wz = np.meshgrid(np.arange(-1.5, 1.5, 0.05), np.arange(0.0, 1.1, 0.05))
    keep = np.abs(wy.ravel()) > 0.45
    wall = np.stack([np.zeros(keep.sum()), wy.ravel()[keep], wz.ravel()[keep]], 1)
    return np.concatenate([floor_cloud(), wall]).astype(np.float32)


def floor_dijkstra(free: np.ndarray, start: tuple, res: float) -> np.ndarray:
    """Shortest 8-neighbour path lengths (m) over the free cells of a 2D grid from ``start``; a
    diagonal step needs both cells beside it free."""
    S = free.shape[0]
    dist = np.full(free.shape, np.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if d > dist[i, j]:
            continue
        for di, dj in itertools.product((-1, 0, 1), repeat=2):
            a, c = i + di, j + dj
            if (di, dj) == (0, 0) or not (0 <= a < S and 0 <= c < S) or not free[a, c]:
                continue
            if di and dj and not (free[i + di, j] and free[i, j + dj]):
                continue
            nd = d + res * (np.sqrt(2) if di and dj else 1.0)
            if nd < dist[a, c] - 1e-12:
                dist[a, c] = nd
                heapq.heappush(heap, (nd, (a, c)))
    return dist
