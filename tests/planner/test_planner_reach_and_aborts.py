"""Degenerate reach boxes (a rail, a fixed height), the view graph's warnings, and aborted moves
marking their node unreachable until the graph is resampled or the occupancy there changes."""

from __future__ import annotations

import numpy as np
import pytest
from planner_helpers import TWO_TABLES_BOXES, box_cloud, make_agent, two_tables_config

from genmos.config import PlannerConfig, ViewGraphConfig
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.priors import uniform_prior
from genmos.octree.region import SearchRegion
from genmos.planner import diagnostics
from genmos.planner.agent import PlannedMove
from genmos.planner.view_graph import sample_view_graph

ROBOT = np.array([0.0, 1.0, 1.2])


@pytest.fixture(scope="module")
def scene():
    region = SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)
    occ = OccupancyOctree(region, inflation=0.2)
    occ.insert_point_cloud(box_cloud(TWO_TABLES_BOXES))
    return region, occ


@pytest.mark.parametrize(
    "lo, hi, fixed",
    [
        ((-0.5, 1.0, 1.2), (0.5, 1.0, 1.2), (1, 2)),  # a 1 m rail along x at y = 1, z = 1.2
        ((-1.0, -1.0, 1.2), (1.0, 1.0, 1.2), (2,)),  # a fixed height
    ],
)
def test_degenerate_reach_samples_on_the_line_or_plane(scene, lo, hi, fixed):
    region, occ = scene
    cfg = ViewGraphConfig(reach_min=lo, reach_max=hi, num_nodes=4, sep=0.2)
    g = sample_view_graph(region, occ, [uniform_prior(region)], ROBOT, cfg, 2.0, np.random.default_rng(0))
    assert g.num_nodes == 5 and g.is_connected()
    nodes = g.positions_world[1:]
    for a in fixed:
        assert np.allclose(nodes[:, a], lo[a])
    assert (nodes >= np.asarray(lo) - 1e-9).all() and (nodes <= np.asarray(hi) + 1e-9).all()
    assert not [n for n in g.notes if n.startswith(("view_graph_small", "no_view_positions"))]


def test_a_short_rail_gives_fewer_nodes_and_says_why(scene):
    region, occ = scene
    cfg = ViewGraphConfig(reach_min=(-0.5, 1.0, 1.2), reach_max=(0.5, 1.0, 1.2), num_nodes=8, sep=0.4)
    g = sample_view_graph(region, occ, [uniform_prior(region)], ROBOT, cfg, 2.0, np.random.default_rng(0))
    assert g.num_nodes < 9
    (note,) = [n for n in g.notes if n.startswith("view_graph_small")]
    assert f"{g.num_nodes - 1} of the 8 view positions" in note and "sep 0.4 m" in note


def test_reach_box_outside_the_region_says_so(scene):
    region, occ = scene
    cfg = ViewGraphConfig(reach_min=(2.0, -1.0, 1.0), reach_max=(3.0, 1.0, 1.2))
    g = sample_view_graph(region, occ, [uniform_prior(region)], ROBOT, cfg, 2.0, np.random.default_rng(0))
    assert g.num_nodes == 1
    (note,) = [n for n in g.notes if n.startswith("no_view_positions")]
    assert "400 lie outside the search region" in note and "make the reach box overlap the region" in note
    assert diagnostics.code_of(note) in diagnostics.BLOCKING


def _agent(planner="greedy"):
    cfg = two_tables_config("uniform", {"type": planner, "num_sims": 50, "max_depth": 4})
    cfg["objects"] = cfg["objects"][:1]
    cfg["search_region"] = {**cfg["search_region"], "octree_size": 16, "res": 0.2}  # 3.2 m, coarse: fast
    cfg["view_graph"] = {"num_nodes": 6, "sep": 0.4, "num_candidates": 150}
    return make_agent(cfg)


@pytest.mark.parametrize("planner", ["greedy", "random", "pouct"])
def test_an_aborted_move_is_not_chosen_again(planner):
    agent = _agent(planner)
    agent.set_planner(PlannerConfig(type=planner, num_sims=50, max_depth=4))
    pose = agent.camera_pose7
    agent.update(pose)
    marked = []
    for _ in range(4):
        a = agent.plan()
        assert isinstance(a, PlannedMove)
        assert a.node_id not in marked
        agent.update(pose)  # the robot did not move: the observation is from where it stands
        if a.node_id != agent.robot_node:
            assert agent.mark_unreachable(a)
            marked.append(a.node_id)
    assert agent.unreachable_nodes == sorted(marked) and marked
    w = diagnostics.plan_warnings(agent)
    assert any(x.startswith("nodes_unreachable") for x in w)


def test_unreachable_until_the_occupancy_there_changes_or_the_graph_is_resampled():
    agent = _agent()
    agent.set_planner(PlannerConfig(type="greedy"))
    pose = agent.camera_pose7
    agent.update(pose)
    a = agent.plan()
    agent.update(pose)
    assert agent.mark_unreachable(a) and agent.unreachable_nodes == [a.node_id]
    # a cloud far from the node changes the occupancy but not around it: the mark stays
    node_pos = agent.graph.positions_world[a.node_id]
    far_point = -np.sign(node_pos[:2]) * 1.5
    agent.update_region(np.array([[far_point[0], far_point[1], 0.05]], dtype=np.float32))
    agent.plan()
    assert agent.unreachable_nodes == [a.node_id]
    agent.update(pose)
    # an obstacle appears 0.3 m beside the node (outside its inflation): the mark is dropped
    for off in np.vstack([np.eye(3), -np.eye(3)]) * 0.3:
        near = node_pos + off
        key, inside = agent.region.world_to_grid(near[None])
        if inside[0] and not agent.occupancy.occupied[tuple(key[0])]:
            break
    version = agent.occupancy.version
    agent.update_region(near[None].astype(np.float32))
    assert agent.occupancy.version > version
    assert agent.occupancy.is_free(node_pos[None])[0]
    agent.plan()
    assert agent.unreachable_nodes == []
    agent.update(pose)
    b = agent.plan()
    agent.update(pose)
    assert agent.mark_unreachable(b)
    agent._resample_graph()
    assert agent.unreachable_nodes == []


def test_every_node_unreachable_is_blocking():
    agent = _agent()
    agent.set_planner(PlannerConfig(type="greedy"))
    pose = agent.camera_pose7
    agent.update(pose)
    agent.prepare_planning()
    for n in range(1, agent.graph.num_nodes):
        assert agent.mark_unreachable(PlannedMove(n, pose, 0.0))
    a = agent.plan()
    assert isinstance(a, PlannedMove) and a.node_id == agent.robot_node  # only "look again" is left
    w = diagnostics.plan_warnings(agent)
    assert any(x.startswith("all_nodes_unreachable") for x in w)
    assert {diagnostics.code_of(x) for x in w} & diagnostics.BLOCKING
