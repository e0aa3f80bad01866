"""Look directions and view positions: a zero direction gives the identity view, the fixed look
candidates are the 26 directions to the 3 x 3 x 3 neighbours, and the view graph keeps its nodes
``sep`` apart also when the belief is concentrated (the coverage pick's separation)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from planner_helpers import TWO_TABLES_BOXES, box_cloud

from genmos.config import ViewGraphConfig
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.priors import groundtruth_prior
from genmos.octree.region import SearchRegion
from genmos.planner.agent import SearchAgent
from genmos.planner.pomdp import View
from genmos.planner.view_graph import sample_view_graph


def test_a_zero_direction_looks_along_grid_x_with_z_up():
    v = View.toward(0.0, 0.0, 0.0)
    assert (v.fx, v.fy, v.fz, v.lx, v.ly, v.lz, v.ux, v.uy, v.uz) == (1, 0, 0, 0, 1, 0, 0, 0, 1)


def test_the_fixed_look_candidates_are_the_26_neighbour_directions():
    rng = np.random.default_rng(0)
    keys = rng.integers(0, 16, size=(50, 3))
    rel = keys + 0.5 - 8.0
    dirs = SearchAgent._look_candidates(keys, rng.random(50), rel, 2)
    fixed = {tuple(d) for d in dirs[-26:].tolist()}
    want = {d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if d != (0.0, 0.0, 0.0)}
    assert fixed == want and len(dirs) == 26 + min(24, len(np.unique(keys >> 2, axis=0)))


@pytest.mark.parametrize("seed", range(4))
def test_view_nodes_stay_sep_apart_around_a_concentrated_belief(seed):
    region = SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)
    occ = OccupancyOctree(region, inflation=0.2)
    occ.insert_point_cloud(box_cloud(TWO_TABLES_BOXES))
    rng = np.random.default_rng(seed)
    targets = [rng.uniform([-1.4, -1.4, 0.3], [1.4, 1.4, 1.8]) for _ in range(2)]
    beliefs = [groundtruth_prior(region, t) for t in targets]
    cfg = ViewGraphConfig(num_nodes=10, sep=0.4, min_degree=2, max_degree=4)
    g = sample_view_graph(region, occ, beliefs, np.array([0.8, -0.8, 1.2]), cfg, 2.0, np.random.default_rng(seed))
    d = np.linalg.norm(g.positions_world[:, None] - g.positions_world[None], axis=2)
    assert g.num_nodes >= 3
    assert d[~np.eye(g.num_nodes, dtype=bool)].min() >= 0.4 - 1e-9
