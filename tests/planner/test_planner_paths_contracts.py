"""PathMap's blocked map against per-cell loops: a mobile base's blocked columns grown by a radius of
exactly one cell (the 4 side neighbours, not the diagonals), and a free base's coarse grid (a coarse
cell is blocked when any of its ground cells is inflated-solid) on a 64^3 region; and POUCT's
``stopped_early`` stat (True exactly when fewer simulations ran than its budget)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from planner_helpers import make_agent, two_tables_config

from genmos.config import MotionConfig, PlannerConfig
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.region import SearchRegion
from genmos.planner.paths import PathMap


@pytest.mark.parametrize("radius, grown", [(0.05, False), (0.1, True)])
def test_a_mobile_base_radius_of_one_cell_blocks_the_side_neighbours(radius, grown):
    region = SearchRegion(np.zeros(3), (1.6, 1.6, 1.6), 16, 0.1)
    occ = OccupancyOctree(region)
    occ.occupied[:, :, 0] = True  # the floor
    occ.occupied[8, 8, 1:3] = True  # a post
    pm = PathMap(region, occ, MotionConfig(base="mobile", base_radius=radius, base_height=0.5, floor_z=-0.7))
    want = np.zeros((16, 16), dtype=bool)
    for i, j in itertools.product(range(16), range(16)):
        want[i, j] = np.hypot(i - 8, j - 8) <= radius / 0.1 + 1e-9
    assert want.sum() == (5 if grown else 1)
    np.testing.assert_array_equal(pm.blocked, want)


def test_a_free_base_on_a_64_cube_blocks_a_coarse_cell_when_any_ground_cell_is_solid():
    rng = np.random.default_rng(0)
    region = SearchRegion(np.zeros(3), (3.2, 3.2, 3.2), 64, 0.05)
    occ = OccupancyOctree(region)
    keys = rng.integers(0, 64, size=(40, 3))
    occ.insert_point_cloud(region.grid_to_world(keys))
    pm = PathMap(region, occ, MotionConfig())
    assert pm.level == 1 and pm.blocked.shape == (32, 32, 32)
    want = np.zeros((32, 32, 32), dtype=bool)
    for i, j, k in np.argwhere(occ.inflated()):
        want[i // 2, j // 2, k // 2] = True
    np.testing.assert_array_equal(pm.blocked, want)


def test_pouct_stopped_early_exactly_when_it_ran_fewer_simulations_than_its_budget():
    agent = make_agent(two_tables_config("uniform"))
    agent.set_planner(PlannerConfig(num_sims=64))
    agent.plan()
    stats = agent.planner.last_stats
    assert stats["stopped_early"] == (stats["num_sims"] < 64)
    assert stats["num_sims"] == 64  # this scene's first plan runs its whole budget
