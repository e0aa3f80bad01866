"""The view graph's parts against brute force: ``connect`` (Euclidean minimum spanning tree from
scipy when the degree bound does not bind; degree bounds, min-degree lifting and notes),
``ViewGraph``'s queries, the coarse scoring level, ``mass_map``, ``covered_mass`` and
``visible_mass`` recomputed cell by cell."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.sparse.csgraph import minimum_spanning_tree

from genmos.octree import OctreeBelief
from genmos.planner.view_graph import (
    ViewGraph,
    _score_level,
    connect,
    covered_mass,
    mass_map,
    visible_mass,
)


def _graph(pos, edges) -> ViewGraph:
    pos = np.asarray(pos, dtype=float)
    return ViewGraph(pos * 0.5, pos, np.asarray(edges, dtype=np.int64).reshape(-1, 2))


@pytest.mark.parametrize("seed", range(4))
def test_connect_unbounded_is_the_euclidean_minimum_spanning_tree(seed):
    pts = np.random.default_rng(seed).uniform(0, 10, size=(9, 3))
    edges, notes = connect(pts, 1, 8)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    mst = minimum_spanning_tree(d).toarray()
    expect = sorted((min(i, j), max(i, j)) for i, j in zip(*np.nonzero(mst)))
    assert [tuple(e) for e in edges.tolist()] == expect and notes == []


@pytest.mark.parametrize("seed, lo, hi", [(0, 2, 3), (1, 3, 4), (2, 2, 2), (3, 4, 8)])
def test_connect_degree_bounds_and_lifting(seed, lo, hi):
    pts = np.random.default_rng(seed).uniform(0, 10, size=(8, 3))
    edges, notes = connect(pts, lo, hi)
    g = _graph(pts, edges)
    deg = g.degrees()
    assert g.is_connected() and deg.max() <= hi
    assert (edges[:, 0] < edges[:, 1]).all() and len({tuple(e) for e in edges.tolist()}) == len(edges)
    assert edges.tolist() == sorted(edges.tolist())
    low = np.flatnonzero(deg < lo)
    assert len(notes) == len(low)
    for i, note in zip(low, notes):
        assert note == f"graph_degree: node {i} has degree {deg[i]} < min_degree {lo} (max_degree {hi} binds)"
    # a node below min_degree has no shorter-than-needed partner left: every other node it could
    # still join is at max_degree or already joined
    E = {tuple(e) for e in edges.tolist()}
    for i in low:
        for j in range(8):
            if j != i and (min(i, j), max(i, j)) not in E:
                assert deg[j] >= hi


def test_connect_lifts_each_node_with_its_nearest_free_partners():
    """Points on a line at 0, 1, 2, 4, 8 with min_degree 2, max 4 (by hand): the tree is the path
    0-1-2-3-4; lifting the ends adds each one's nearest missing partner, 0-2 and 4-2."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [4, 0, 0], [8, 0, 0]], dtype=float)
    edges, notes = connect(pts, 2, 4)
    assert notes == []
    assert edges.tolist() == [[0, 1], [0, 2], [1, 2], [2, 3], [2, 4], [3, 4]]


def test_connect_small_and_degenerate_cases():
    assert connect(np.zeros((1, 3)), 2, 4)[0].shape == (0, 2)
    assert connect(np.zeros((0, 3)), 2, 4)[0].shape == (0, 2)
    assert connect(np.array([[0.0, 0, 0], [1, 0, 0]]), 3, 4)[0].tolist() == [[0, 1]]
    tri = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0]])
    edges, notes = connect(tri, 5, 5)  # min_degree capped at K - 1: the complete graph, no note
    assert edges.tolist() == [[0, 1], [0, 2], [1, 2]] and notes == []
    line = np.array([[0.0, 0, 0], [1, 0, 0], [5, 0, 0], [6, 0, 0]])
    edges, notes = connect(line, 1, 1)  # a matching of nearest pairs, noted
    assert edges.tolist() == [[0, 1], [2, 3]]
    assert notes[0] == "graph_degree: max_degree 1 too small to connect 4 nodes"


def test_viewgraph_queries():
    g = _graph([[0, 0, 0], [1, 0, 0], [0, 3, 0], [9, 9, 9]], [[0, 2], [0, 1]])
    assert g.num_nodes == 4
    assert g.neighbors() == [[1, 2], [0], [0], []]
    assert g.degrees().tolist() == [2, 1, 1, 0]
    assert not g.is_connected()
    assert _graph([[0, 0, 0]], []).is_connected() and _graph([[0, 0, 0]], []).degrees().tolist() == [0]
    assert _graph([[0, 0, 0], [1, 1, 1]], []).degrees().dtype == np.int64
    # positions_world = grid / 2 (exact in binary): node 1 at (0.5, 0, 0), node 2 at (0, 1.5, 0)
    assert g.nearest_node([0.5, 0.0, 0.0], 0.0) == 1
    assert g.nearest_node([0.375, 0.0, 0.0], 0.125) == 1  # exactly at tol counts
    assert g.nearest_node([0.3, 0.0, 0.0], 0.3) == 1  # both within tol: the closer
    assert g.nearest_node([0.25, 0.0, 0.0], 0.125) is None
    assert g.nearest_node([0.0, 1.25, 0.0], 0.25) == 2


@pytest.mark.parametrize("size, wanted, level", [(32, 2, 2), (32, 0, 1), (64, 0, 2), (128, 1, 3), (16, 9, 4),
                                                 (16, 0, 0), (8, 3, 3)])
def test_score_level_is_the_first_at_most_4096_cells(size, wanted, level):
    assert _score_level(size, wanted) == level
    assert (size >> level) ** 3 <= 4096


def _beliefs(seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(2):
        v = rng.random((8, 8, 8)) * (rng.random((8, 8, 8)) < 0.3)
        out.append(OctreeBelief(8, values=v))
    return out


@pytest.mark.parametrize("level", [0, 1, 2])
def test_mass_map_against_dense_sums(level):
    bs = _beliefs(0)
    centers, mass = mass_map(bs, 8, level)
    s, r = 8 >> level, 1 << level
    expect = {}
    for i, j, k in itertools.product(range(s), repeat=3):
        m = sum(b.prob_grid(0)[i * r:(i + 1) * r, j * r:(j + 1) * r, k * r:(k + 1) * r].sum() for b in bs)
        if m > 0:
            expect[((i + 0.5) * r, (j + 0.5) * r, (k + 0.5) * r)] = m
    assert [tuple(c) for c in centers.tolist()] == list(expect)
    np.testing.assert_allclose(mass, list(expect.values()), rtol=1e-12)


def test_covered_mass_against_brute_force():
    bs = _beliefs(1)
    g = _graph([[1.0, 1.0, 1.0], [6.0, 6.0, 2.0]], [[0, 1]])
    for reach in (0.5, 1.0, 2.0, 3.5, 20.0):
        total = covered = 0.0
        P = sum(b.prob_grid(0) for b in bs)  # size 8 scores at level 0
        for key in np.argwhere(P > 0):
            c = key + 0.5
            total += P[tuple(key)]
            if min(np.sum((c - p) ** 2) for p in g.positions_grid) <= reach * reach:
                covered += P[tuple(key)]
        assert covered_mass(g, bs, 8, reach, 0) == pytest.approx(covered / total, rel=1e-12), reach
    on = _graph([[0.5, 0.5, 2.5]], [])  # exactly reach 2 from the cell (0, 0, 0)'s centre
    one = OctreeBelief(8, values=np.pad(np.ones((1, 1, 1)), ((0, 7), (0, 7), (0, 7))))
    assert covered_mass(on, [one], 8, 2.0, 0) == 1.0
    assert covered_mass(on, [one], 8, 1.999, 0) == 0.0
    assert covered_mass(on, [], 8, 0.1, 0) == 1.0


def test_visible_mass_is_the_mean_over_targets_of_the_seen_fraction():
    bs = _beliefs(2)
    rng = np.random.default_rng(3)
    vis = [rng.random(512) < 0.2 for _ in range(3)]
    union = vis[0] | vis[1] | vis[2]
    expect = np.mean([b.prob_grid(0).ravel()[union].sum() for b in bs])
    got = visible_mass(bs, [bytearray(v.astype(np.uint8).tobytes()) for v in vis])
    assert got == pytest.approx(expect, rel=1e-12)
    assert visible_mass([], [bytearray(512)]) == 1.0
    assert visible_mass(bs, [bytearray(512)]) == 0.0
