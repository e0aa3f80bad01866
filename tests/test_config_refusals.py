"""CreateAgent's geometric refusals: a cube smaller than the region, a reach box missing the region."""

from __future__ import annotations

import math

import pytest

from genmos.config import load_agent_config
from genmos.errors import InvalidConfigError

S45 = math.sin(math.pi / 8)
C45 = math.cos(math.pi / 8)


def _cfg(region: dict, view_graph: dict | None = None) -> dict:
    return {"search_region": region, "objects": [{"id": "cup"}], "view_graph": view_graph or {}}


def test_cube_smaller_than_the_region_names_the_fix():
    with pytest.raises(InvalidConfigError, match=r"search_region: the octree cube \(octree_size 32 x res 0.1 = 3.2 m") as e:
        load_agent_config(_cfg({"octree_size": 32, "res": 0.1, "region_size": [4.0, 3.0, 2.0]}))
    msg = str(e.value)
    assert "raise res to >= 0.125" in msg and "raise octree_size to 64" in msg and "at most 3.2 m" in msg
    load_agent_config(_cfg({"octree_size": 32, "res": 0.125, "region_size": [4.0, 3.0, 2.0]}))
    # at the largest octree no bigger octree_size is offered
    with pytest.raises(InvalidConfigError) as e:
        load_agent_config(_cfg({"octree_size": 128, "res": 0.01, "region_size": [2.0, 1.0, 1.0], "inflation": 0.0}))
    assert "octree_size to" not in str(e.value) and "raise res to >= 0.01562" in str(e.value)


def test_reach_box_against_a_rotated_region():
    # a 2 x 2 x 2 region rotated 45 deg about z: its corners reach x = +-1.414 on the axes
    region = {"octree_size": 32, "res": 0.1, "region_size": [2.0, 2.0, 2.0], "center": [0.0, 0.0, 1.0],
              "rotation": [0.0, 0.0, S45, C45]}
    # meets the world-aligned bounding box of the region but not the rotated box itself
    corner = {"reach_min": [1.0, 1.0, 1.0], "reach_max": [1.3, 1.3, 1.0]}
    with pytest.raises(InvalidConfigError, match="view_graph.reach_min / reach_max: the reach box .* does not meet"):
        load_agent_config(_cfg(region, corner))
    # a rail along x through the region's rotated corner at x = 1.414
    rail = {"reach_min": [1.2, 0.0, 1.2], "reach_max": [2.0, 0.0, 1.2]}
    assert load_agent_config(_cfg(region, rail)).view_graph.reach_min == (1.2, 0.0, 1.2)


def test_degenerate_and_inverted_reach():
    region = {"center": [0.0, 0.0, 1.2]}
    point = {"reach_min": [0.5, 0.5, 1.2], "reach_max": [0.5, 0.5, 1.2]}  # a fixed camera position
    assert load_agent_config(_cfg(region, point)).view_graph.reach_max == (0.5, 0.5, 1.2)
    with pytest.raises(InvalidConfigError, match=r"must not exceed reach_max .* \(equal on an axis is a rail"):
        load_agent_config(_cfg(region, {"reach_min": [0.5, 0.5, 1.3], "reach_max": [0.6, 0.6, 1.2]}))
