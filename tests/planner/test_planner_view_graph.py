"""View-position graph: separation, freeness, connectivity, degrees, resampling, degenerate cases."""

from __future__ import annotations

import numpy as np
import pytest
from planner_helpers import TWO_TABLES_BOXES, box_cloud, make_agent, two_tables_config

from genmos.config import PlannerConfig, ViewGraphConfig
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.priors import groundtruth_prior, uniform_prior
from genmos.octree.region import SearchRegion
from genmos.planner.view_graph import (
    ViewGraph,
    connect,
    covered_mass,
    node_visibility,
    sample_view_graph,
)

ROBOT = np.array([0.8, -0.8, 1.2])


@pytest.fixture(scope="module")
def scene():
    region = SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)
    occ = OccupancyOctree(region, inflation=0.2)
    occ.insert_point_cloud(box_cloud(TWO_TABLES_BOXES))
    return region, occ


def _graph(scene, seed=0, beliefs=None, **kw):
    region, occ = scene
    cfg = ViewGraphConfig(**kw)
    beliefs = [uniform_prior(region)] if beliefs is None else beliefs
    return sample_view_graph(region, occ, beliefs, ROBOT, cfg, 2.0, np.random.default_rng(seed))


def _check_degrees(g: ViewGraph, lo: int, hi: int) -> None:
    deg = g.degrees()
    assert deg.max() <= hi
    assert deg.min() >= min(lo, g.num_nodes - 1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_graph_properties(scene, seed):
    region, occ = scene
    g = _graph(scene, seed, num_nodes=10, sep=0.4, min_degree=2, max_degree=4)
    assert g.num_nodes == 11
    np.testing.assert_allclose(g.positions_world[0], ROBOT)
    d = np.linalg.norm(g.positions_world[:, None] - g.positions_world[None], axis=2)
    assert d[~np.eye(g.num_nodes, dtype=bool)].min() >= 0.4
    assert occ.is_free(g.positions_world[1:]).all()  # free in the inflated occupancy
    keys, inside = region.world_to_grid(g.positions_world[1:])
    assert inside.all()
    occupied = np.argwhere(occ.occupied)
    dist_to_obstacle = np.linalg.norm((occupied[None] - keys[:, None]), axis=2).min(axis=1) * region.res
    assert dist_to_obstacle.min() >= 0.2 - 1e-9  # inflation 0.2 m
    assert g.is_connected()
    _check_degrees(g, 2, 4)
    assert (g.edges[:, 0] < g.edges[:, 1]).all()
    assert len({tuple(e) for e in g.edges.tolist()}) == len(g.edges)


def test_graph_stays_in_the_reachable_box(scene):
    lo, hi = (0.2, -1.4, 0.9), (1.5, 0.0, 1.6)
    g = _graph(scene, 0, reach_min=lo, reach_max=hi, num_nodes=6, sep=0.3)
    assert g.num_nodes == 7
    assert ((g.positions_world[1:] >= lo) & (g.positions_world[1:] <= hi)).all()


def test_graph_is_deterministic_for_a_seed(scene):
    a, b = _graph(scene, 7), _graph(scene, 7)
    np.testing.assert_array_equal(a.positions_world, b.positions_world)
    np.testing.assert_array_equal(a.edges, b.edges)
    assert not np.array_equal(a.positions_world, _graph(scene, 8).positions_world)


@pytest.mark.parametrize("k,lo,hi", [(2, 1, 1), (5, 2, 2), (12, 3, 3), (30, 1, 6), (9, 4, 8)])
def test_connect_bounds(k, lo, hi):
    pts = np.random.default_rng(k).random((k, 3)) * 10
    edges, notes = connect(pts, lo, hi)
    g = ViewGraph(pts, pts, edges, notes)
    assert g.is_connected() and not notes
    _check_degrees(g, lo, hi)


def test_connect_max_degree_one_is_noted():
    pts = np.random.default_rng(0).random((5, 3))
    edges, notes = connect(pts, 1, 1)
    g = ViewGraph(pts, pts, edges, notes)
    assert g.degrees().max() <= 1 and notes and not g.is_connected()


def test_nodes_scored_by_belief_mass(scene):
    region, _ = scene
    target = (-0.8, -0.8, 0.8)
    g = _graph(scene, 0, beliefs=[groundtruth_prior(region, target)], num_nodes=5, sep=0.3)
    d = np.linalg.norm(g.positions_world[1:] - np.asarray(target), axis=1)
    assert (d <= 2.0 + 0.2).all()  # every kept node has the target within reach
    assert covered_mass(g, [groundtruth_prior(region, target)], 32, 20.0, 2) == 1.0
    far = ViewGraph(ROBOT[None], region.world_to_grid_coords(ROBOT[None]), np.zeros((0, 2), int))
    assert covered_mass(far, [groundtruth_prior(region, (-1.5, 1.5, 2.2))], 32, 5.0, 2) == 0.0


def test_no_free_candidate_gives_the_robot_node_alone():
    region = SearchRegion((0.0, 0.0, 0.8), (1.6, 1.6, 1.6), 16, 0.1)
    occ = OccupancyOctree(region, inflation=0.0)
    occ.insert_point_cloud(box_cloud([((-0.8, -0.8, 0.0), (0.8, 0.8, 1.6))], spacing=0.05))
    g = sample_view_graph(region, occ, [uniform_prior(region)], (0.0, 0.0, 0.8), ViewGraphConfig(), 2.0,
                          np.random.default_rng(0))
    assert g.num_nodes == 1 and g.edges.shape == (0, 2)
    assert any("no free candidate" in n for n in g.notes)
    assert any("inside an inflated obstacle" in n for n in g.notes)


def test_agent_in_a_full_box_still_plans():
    cfg = two_tables_config("uniform")
    cfg["objects"] = cfg["objects"][:1]
    cfg["search_region"] = {"octree_size": 16, "res": 0.1, "region_size": [1.6, 1.6, 1.6], "center": [0, 0, 0.8]}
    agent = make_agent(cfg, boxes=[((-0.8, -0.8, 0.0), (0.8, 0.8, 1.6))], pose=np.array([0, 0, 0.8, 0, 0, 0, 1.0]))
    agent.set_planner(PlannerConfig(num_sims=30))
    planned = agent.plan()
    assert planned.action.name in ("find", "move-0")
    assert agent.graph.num_nodes == 1


def test_resampling_follows_covered_mass():
    cfg = two_tables_config("uniform")
    near_robot = [0.6, -0.6, 1.2]
    for o in cfg["objects"]:
        o["prior"] = {"type": "groundtruth", "position": near_robot}
    cfg["detectors"] = {o["id"]: {"far": 0.8} for o in cfg["objects"]}
    agent = make_agent(cfg)
    agent.set_planner(PlannerConfig(num_sims=20))
    agent.plan()
    n0 = agent.graph_resamples
    agent.plan()
    assert agent.graph_resamples == n0  # same place, mass still covered
    # move both beliefs to a far corner no node reaches: covered mass drops below the threshold
    corner = (-1.4, 1.4, 2.2)
    for oid in agent.object_ids:
        agent.beliefs[oid] = groundtruth_prior(agent.region, corner)
    assert covered_mass(agent.graph, list(agent.beliefs.values()), 32, 8.0, 2) < 0.4
    agent.plan()
    assert agent.graph_resamples == n0 + 1
    d = np.linalg.norm(agent.graph.positions_world[1:] - np.asarray(corner), axis=1)
    assert d[0] <= 0.8 + 0.35  # best-scored node first: it reaches the corner (coarse scoring tolerance)
    assert covered_mass(agent.graph, list(agent.beliefs.values()), 32, 8.0, 2) >= 0.4


def test_node_visibility_respects_occlusion(scene):
    region, occ = scene
    vis = np.frombuffer(node_visibility(region, occ, (0.8, -0.8, 1.2), 2.0), dtype=np.uint8).reshape(32, 32, 32)
    # behind the separating board (x < -0.05) at low height from a camera at x = 0.8: hidden
    k_hidden, _ = region.world_to_grid(np.array([[-0.4, -0.8, 0.3]]))
    k_seen, _ = region.world_to_grid(np.array([[0.8, 0.2, 1.2]]))
    assert vis[tuple(k_seen[0])] == 1 and vis[tuple(k_hidden[0])] == 0
    k_far, _ = region.world_to_grid(np.array([[-1.5, 1.5, 2.3]]))  # 3.5 m away: out of range
    assert vis[tuple(k_far[0])] == 0
