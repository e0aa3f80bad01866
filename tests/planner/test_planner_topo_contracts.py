"""SampleTopoGraph's edge rule and floor helpers against second implementations in the test: the
edges (min_degree nearest + the minimum spanning tree, non-tree edges over max_degree dropped
longest first) by plain loops and a Kruskal tree, the covered mass by summing each column once,
the start snapped to the nearest free column, a one-place graph."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from genmos.planner.topo_graph import _edges, covered_mass, reachable_from, sample_topo_graph


def _kruskal(dist):
    """Minimum spanning forest over the finite pairs (ties by index), as a set of (i, j), i < j."""
    M = len(dist)
    parent = list(range(M))

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a

    tree = set()
    pairs = [(dist[a, b], a, b) for a in range(M) for b in range(a + 1, M) if np.isfinite(dist[a, b])]
    for _, i, j in sorted(pairs):
        ri, rj = root(i), root(j)
        if ri != rj:
            parent[ri] = rj
            tree.add((i, j))
    return tree


def _edges_ref(dist, min_degree, max_degree):
    M = len(dist)
    tree = _kruskal(dist)
    edges = set(tree)
    for i in range(M):
        near = sorted((dist[i, j], j) for j in range(M) if j != i and np.isfinite(dist[i, j]))
        for _, j in near[:min_degree]:
            edges.add((min(i, j), max(i, j)))
    deg = [sum(1 for e in edges if n in e) for n in range(M)]
    for e in sorted(edges - tree, key=lambda e: (-dist[e], e)):
        if deg[e[0]] > max_degree or deg[e[1]] > max_degree:
            edges.discard(e)
            deg[e[0]] -= 1
            deg[e[1]] -= 1
    return edges


def _random_dist(rng, M, blocks=1):
    """Euclidean distances of random points (distinct, so the tree is unique); ``blocks`` groups that
    cannot reach each other (inf between them)."""
    pts = rng.random((M, 2)) * 10
    d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1))
    group = np.arange(M) % blocks
    d[group[:, None] != group[None]] = np.inf
    return d


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("min_degree, max_degree", [(1, 2), (2, 3), (3, 3), (4, 4)])
def test_edges_equal_the_documented_rule(seed, min_degree, max_degree):
    rng = np.random.default_rng(seed)
    dist = _random_dist(rng, 9)
    got = _edges(dist, min_degree, max_degree)
    assert got.shape[1] == 2 and got.dtype == np.int64
    assert {tuple(e) for e in got.tolist()} == _edges_ref(dist, min_degree, max_degree)
    assert (got[:, 0] < got[:, 1]).all() and got.tolist() == sorted(got.tolist())


@pytest.mark.parametrize("seed", range(3))
def test_edges_never_join_places_that_cannot_reach_each_other(seed):
    rng = np.random.default_rng(seed)
    dist = _random_dist(rng, 8, blocks=2)
    got = {tuple(e) for e in _edges(dist, 3, 5).tolist()}
    assert got == _edges_ref(dist, 3, 5)
    assert all(np.isfinite(dist[e]) for e in got)


def test_a_one_place_graph_has_no_edges():
    got = _edges(np.zeros((1, 1)), 2, 4)
    assert got.shape == (0, 2) and got.dtype == np.int64
    free = np.zeros((6, 6), dtype=bool)
    free[2, 3] = True
    g = sample_topo_graph(free, [np.full((6, 6), 1 / 36)], np.array([2, 3]), 0.3, 5, 0.9, 2, 4, 3,
                          np.random.default_rng(0))
    assert g.num_nodes == 1 and g.edges.shape == (0, 2) and g.neighbors(0) == []
    assert g.dist.tolist() == [[0.0]]


def test_reachable_from_a_blocked_start_begins_at_the_nearest_free_column():
    free = np.ones((7, 7), dtype=bool)
    free[:, 3] = False  # a wall splitting the floor
    free[1, 1] = False  # the start, blocked; nearest free columns: (1, 0), (0, 1), (2, 1), (1, 2) at 1
    free[0, 1] = free[2, 1] = free[1, 2] = False  # ... leaving (1, 0) the nearest
    reach, d = reachable_from(free, np.array([1, 1]), 0.5)
    assert d[1, 0] == 0.0
    assert not reach[:, 3:].any()  # the other side of the wall
    left = {(i, j) for i in range(7) for j in range(3) if free[i, j]}
    assert {tuple(c) for c in np.argwhere(reach)} == left - {(0, 2)}  # (0, 2): its 3 neighbours blocked
    assert d[0, 0] == pytest.approx(0.5) and d[2, 0] == pytest.approx(0.5)


def test_covered_mass_sums_each_column_of_the_union_once():
    rng = np.random.default_rng(2)
    S = 14
    probs = [rng.random((S, S)), rng.random((S, S))]
    cells = np.array([[4, 4], [5, 7], [9, 3], [4, 5]])  # overlapping squares, away from the edges
    for side in (3, 4, 5):
        inside = set()
        for i, j in cells:  # rows i - side // 2 .. i - side // 2 + side - 1, as footprint_mass
            lo_i, lo_j = i - side // 2, j - side // 2
            inside |= set(itertools.product(range(lo_i, lo_i + side), range(lo_j, lo_j + side)))
        ref = sum(probs[0][a, b] + probs[1][a, b] for a, b in inside)
        assert covered_mass(probs, cells, side) == pytest.approx(ref, rel=1e-12), side
    assert covered_mass([], cells, side) == 0.0
