"""OccupancyOctree.inflated against a brute-force ball dilation on random grids."""

import numpy as np
import pytest

from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.region import SearchRegion


def _brute(solid: np.ndarray, r: float) -> np.ndarray:
    """Every cell whose centre is within r cells of some solid cell's centre (pairwise distances)."""
    cells = np.argwhere(np.ones_like(solid))
    occ = np.argwhere(solid)
    d2 = ((cells[:, None, :] - occ[None, :, :]) ** 2).sum(axis=2)
    return (d2 <= r * r + 1e-9).any(axis=1).reshape(solid.shape)  # 0.3 / 0.1 = 2.9999...: 3 cells count


@pytest.mark.parametrize("inflation", [0.1, 0.15, 0.2, 0.25, 0.3])
@pytest.mark.parametrize("seed", [0, 1])
def test_inflated_equals_the_ball_dilation(inflation, seed):
    rng = np.random.default_rng(seed)
    region = SearchRegion(np.zeros(3), (0.8, 0.8, 0.8), 8, 0.1)
    occ = OccupancyOctree(region, inflation=inflation)
    occ.occupied = rng.random((8, 8, 8)) < 0.03
    occ.occupied[rng.integers(0, 8, 3)[0], 4, 4] = True
    np.testing.assert_array_equal(occ.inflated(), _brute(occ.occupied, inflation / 0.1))


def test_inflation_below_one_cell_changes_nothing():
    region = SearchRegion(np.zeros(3), (0.8, 0.8, 0.8), 8, 0.1)
    occ = OccupancyOctree(region, inflation=0.05)
    occ.occupied[3, 3, 3] = True
    np.testing.assert_array_equal(occ.inflated(), occ.occupied)
