"""SearchRegion's limits and refusals: the largest octree (MAX_OCTREE_SIZE) is accepted and the next
power of two is not; a bad res, region size or level is refused by a message naming it and its value."""

from __future__ import annotations

import numpy as np
import pytest

from genmos.errors import InvalidInputError
from genmos.octree.region import MAX_OCTREE_SIZE, SearchRegion


def test_the_largest_octree_is_accepted_and_the_next_power_of_two_refused():
    r = SearchRegion((0.0, 0.0, 0.0), (12.8, 12.8, 12.8), MAX_OCTREE_SIZE, 0.1)
    assert r.octree_size == MAX_OCTREE_SIZE and r.max_level == int(np.log2(MAX_OCTREE_SIZE))
    with pytest.raises(InvalidInputError, match=f"power of two in 2..{MAX_OCTREE_SIZE}, got {2 * MAX_OCTREE_SIZE}"):
        SearchRegion((0.0, 0.0, 0.0), (12.8, 12.8, 12.8), 2 * MAX_OCTREE_SIZE, 0.1)


@pytest.mark.parametrize("res", [0.0, -0.1, float("inf")])
def test_a_bad_res_is_named(res):
    with pytest.raises(InvalidInputError, match=f"^res must be a finite number > 0, got {res}$"):
        SearchRegion((0.0, 0.0, 0.0), (1.6, 1.6, 1.6), 16, res)


def test_a_bad_region_size_is_named():
    with pytest.raises(InvalidInputError, match=r"^region_size entries must be > 0, got \[1.6, 0.0, 1.6\]$"):
        SearchRegion((0.0, 0.0, 0.0), (1.6, 0.0, 1.6), 16, 0.1)
    with pytest.raises(InvalidInputError, match="^region_size must be 3 finite numbers"):
        SearchRegion((0.0, 0.0, 0.0), (1.6, 1.6), 16, 0.1)


@pytest.mark.parametrize("level", [-1, 5, 1.0])
def test_a_bad_level_is_named(level):
    r = SearchRegion((0.0, 0.0, 0.0), (1.6, 1.6, 1.6), 16, 0.1)
    with pytest.raises(InvalidInputError, match=rf"^level must be an integer in 0..4, got {level}$"):
        r.grid_to_world(np.zeros((1, 3), dtype=np.int64), level=level)
