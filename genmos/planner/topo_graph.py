"""SampleTopoGraph (thesis, COS-POMDP appendix): a topological graph of reachable places.

Places are free floor columns (``GlobalLevel.free_floor``) connected to the robot's column. Each
candidate's weight ``p(c)`` is the belief of the unfound targets inside the square local region
(side ``local_size``) centred on it: what a stay there would search (the thesis assigns each cell
to its closest candidate; a stay here searches a whole local region, so its mass is the weight).
Node 0 is the robot's own column; up to ``num_places - 1`` more are drawn without replacement
with probability proportional to ``p`` (Gumbel top-k), keeping every pair at least ``place_sep``
apart. Edges: each place joins its ``min_degree`` nearest places (path length over the free
floor, 8-connected grid, Dijkstra), plus the minimum spanning tree over the path lengths so the
graph is connected; edges beyond ``max_degree`` are dropped longest first unless they are tree
edges. Places are resampled when the covered mass (belief of the unfound targets in the union of
the places' local regions) falls below ``resample_threshold`` x its value at sampling.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra, minimum_spanning_tree


@dataclass
class TopoGraph:
    """``cells (M, 2)`` column indices, ``edges (E, 2)`` (i < j), ``dist (M, M)`` path lengths (m,
    inf = unreachable), ``covered_at_sampling``; ``unreachable`` places marked by aborted moves."""

    cells: np.ndarray
    edges: np.ndarray
    dist: np.ndarray
    covered_at_sampling: float = 0.0
    unreachable: set = field(default_factory=set)
    positions_world: np.ndarray | None = None  # (M, 3) place positions at camera height (set by the agent)
    notes: list = field(default_factory=list)  # "<code>: <message>" strings, like ViewGraph.notes

    @property
    def num_nodes(self) -> int:
        return len(self.cells)

    def neighbors(self, n: int) -> list[int]:
        e = self.edges
        out = np.concatenate([e[e[:, 0] == n, 1], e[e[:, 1] == n, 0]]) if len(e) else np.zeros(0, int)
        return sorted(int(x) for x in out)


def footprint_mass(p: np.ndarray, side_cells: int) -> np.ndarray:
    """(S, S): sum of ``p`` over the ``side_cells`` x ``side_cells`` square centred on each column
    (exact box sums from a summed-area table; the square is clipped at the grid's edges)."""
    S = p.shape[0]
    sat = np.zeros((S + 1, S + 1))
    sat[1:, 1:] = p.cumsum(0).cumsum(1)
    lo = np.arange(S) - side_cells // 2
    hi = lo + side_cells
    lo, hi = np.clip(lo, 0, S), np.clip(hi, 0, S)
    return sat[hi][:, hi] - sat[lo][:, hi] - sat[hi][:, lo] + sat[lo][:, lo]


def _grid_graph(free: np.ndarray, res: float):
    """Sparse 8-connected graph over the free columns (edge weights in m); returns (graph, index map)."""
    S = free.shape[0]
    idx = -np.ones((S, S), dtype=np.int64)
    cells = np.argwhere(free)
    idx[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    rows, cols, w = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = cells
        b = cells + (di, dj)
        ok = (b >= 0).all(axis=1) & (b < S).all(axis=1)
        a, b = a[ok], b[ok]
        ok = free[b[:, 0], b[:, 1]]
        if di and dj:  # a diagonal step needs both side cells free (no corner cutting)
            ok &= free[a[:, 0] + di, a[:, 1]] & free[a[:, 0], a[:, 1] + dj]
        a, b = a[ok], b[ok]
        rows.append(idx[a[:, 0], a[:, 1]])
        cols.append(idx[b[:, 0], b[:, 1]])
        w.append(np.full(len(a), res * (np.sqrt(2.0) if di and dj else 1.0)))
    n = len(cells)
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    g = coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n, n))
    return g.tocsr(), idx


def reachable_from(free: np.ndarray, start: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """(reachable (S, S) bool, path length (S, S) m from ``start``): free columns joined to ``start``
    (the nearest free column when ``start`` is not free)."""
    S = free.shape[0]
    if not free.any():
        return np.zeros_like(free), np.full(free.shape, np.inf)
    s = np.asarray(start, dtype=np.int64)
    if not (0 <= s[0] < S and 0 <= s[1] < S and free[s[0], s[1]]):
        cells = np.argwhere(free)
        s = cells[np.argmin(((cells - s) ** 2).sum(axis=1))]
    g, idx = _grid_graph(free, res)
    d = dijkstra(g, indices=int(idx[s[0], s[1]]))
    out = np.full((S, S), np.inf)
    cells = np.argwhere(free)
    out[cells[:, 0], cells[:, 1]] = d
    return np.isfinite(out), out


def covered_mass(probs: list[np.ndarray], cells: np.ndarray, side_cells: int) -> float:
    """Belief of ``probs`` (summed) inside the union of the squares around ``cells``."""
    if not probs:
        return 0.0
    p = np.sum(probs, axis=0)
    S = p.shape[0]
    m = np.zeros((S, S), dtype=bool)
    for i, j in np.asarray(cells, dtype=np.int64):
        lo_i, lo_j = max(0, i - side_cells // 2), max(0, j - side_cells // 2)
        m[lo_i:lo_i + side_cells, lo_j:lo_j + side_cells] = True
    return float(p[m].sum())


def sample_topo_graph(free: np.ndarray, probs: list[np.ndarray], robot_cell, res: float, num_places: int,
                      place_sep: float, min_degree: int, max_degree: int, side_cells: int,
                      rng: np.random.Generator) -> TopoGraph:
    """SampleTopoGraph over the free floor ``free (S, S)`` (module doc); ``probs``: the unfound
    targets' 2D beliefs; ``robot_cell`` (2,) the robot's column; ``side_cells`` the local region's
    side in columns. Deterministic under ``rng``."""
    reach, _ = reachable_from(free, robot_cell, res)
    S = free.shape[0]
    start = np.asarray(robot_cell, dtype=np.int64)
    if not (0 <= start[0] < S and 0 <= start[1] < S) or not reach[start[0], start[1]]:
        cand = np.argwhere(reach)
        start = cand[np.argmin(((cand - start) ** 2).sum(axis=1))] if len(cand) else np.clip(start, 0, S - 1)
    weight = footprint_mass(np.sum(probs, axis=0), side_cells) if probs else np.ones((S, S))
    cand = np.argwhere(reach)
    chosen = [start]
    if len(cand):
        w = weight[cand[:, 0], cand[:, 1]] + 1e-12
        keys = np.log(w) + rng.gumbel(size=len(w))
        order = cand[np.argsort(-keys, kind="stable")]
        sep2 = (place_sep / res) ** 2
        pts = np.asarray(chosen, dtype=np.float64)
        for c in order:  # greedy over the drawn order: at most num_places accepted, usually few tried
            if len(chosen) >= num_places:
                break
            if np.min(((pts - c) ** 2).sum(axis=1)) >= sep2 - 1e-9:
                chosen.append(c)
                pts = np.vstack([pts, c])
    cells = np.asarray(chosen, dtype=np.int64).reshape(-1, 2)
    dist = _pairwise_paths(free, cells, res)
    edges = _edges(dist, min_degree, max_degree)
    return TopoGraph(cells, edges, dist, covered_mass(probs, cells, side_cells))


def _pairwise_paths(free: np.ndarray, cells: np.ndarray, res: float) -> np.ndarray:
    M = len(cells)
    if M == 1 or not free.any():
        d = np.full((M, M), np.inf)
        np.fill_diagonal(d, 0.0)
        return d
    g, idx = _grid_graph(free, res)
    src = idx[cells[:, 0], cells[:, 1]]
    d = np.full((M, M), np.inf)
    ok = src >= 0
    if ok.any():
        full = dijkstra(g, indices=src[ok])
        rows = np.flatnonzero(ok)
        for r, row in zip(rows, full):
            d[r, ok] = row[src[ok]]
    np.fill_diagonal(d, 0.0)
    return d


def _edges(dist: np.ndarray, min_degree: int, max_degree: int) -> np.ndarray:
    """Edges (i < j): min_degree nearest reachable places each, plus the MST, degrees capped (module doc)."""
    M = len(dist)
    if M < 2:
        return np.zeros((0, 2), dtype=np.int64)
    finite = np.where(np.isfinite(dist), dist, 0.0)
    mst = minimum_spanning_tree(np.where(np.isfinite(dist), np.maximum(finite, 1e-9), 0.0)).tocoo()
    tree = {(min(a, b), max(a, b)) for a, b in zip(mst.row.tolist(), mst.col.tolist())}
    edges = set(tree)
    for i in range(M):
        order = [j for j in np.argsort(dist[i], kind="stable").tolist() if j != i and np.isfinite(dist[i, j])]
        for j in order[:min_degree]:
            edges.add((min(i, j), max(i, j)))
    deg = np.zeros(M, dtype=np.int64)
    for a, b in edges:
        deg[a] += 1
        deg[b] += 1
    for a, b in sorted(edges - tree, key=lambda e: -dist[e]):
        if deg[a] > max_degree or deg[b] > max_degree:
            edges.discard((a, b))
            deg[a] -= 1
            deg[b] -= 1
    return np.asarray(sorted(edges), dtype=np.int64).reshape(-1, 2)
