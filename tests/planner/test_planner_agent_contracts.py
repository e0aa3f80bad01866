"""SearchAgent and baseline-planner contracts the mutation sample found untested: the failed-Find
box (against a per-cell loop over the box, at the region's corners), an update once every
target is found, object_beliefs' default level, the Greedy planner's choice when the robot
already stands at the best node, the planners' report before any plan."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from planner_helpers import make_agent, two_tables_config

from genmos.config import PlannerConfig
from genmos.errors import UnknownObjectError
from genmos.octree.observation import Detection
from genmos.planner.agent import PlannedFind, PlannedMove, look_pose
from genmos.planner.planners import PLANNERS, make_planner

CUP = (-0.8, -0.8, 0.8)


def _uniform_agent():
    return make_agent(two_tables_config("uniform"))


def _box_cells(agent, loc, size):
    """Cells any point of the closed box ``loc +- (size / 2 + res)`` lies in (the region is axis-aligned:
    cell k spans origin + [k, k + 1) res), clipped to the grid."""
    reg = agent.region
    S, res = reg.octree_size, reg.res
    origin = reg.center - S * res / 2
    half = size / 2 + res
    lo = (np.asarray(loc) - half - origin) / res
    hi = (np.asarray(loc) + half - origin) / res
    axes = [[k for k in range(S) if k <= hi[d] and k + 1 > lo[d]] or ([0] if hi[d] < 0 else [S - 1])
            for d in range(3)]
    return set(itertools.product(*axes))


@pytest.mark.parametrize("corner", ["low", "high", "inside"])
def test_a_failed_find_scales_the_cells_of_its_box_by_1e3(corner):
    a, b = _uniform_agent(), _uniform_agent()
    reg = a.region
    res = reg.res
    g = np.argwhere(reg.region_mask())  # G*'s first and last cells on each axis
    lo_w = reg.grid_coords_to_world(g.min(axis=0)[None].astype(float))[0]
    hi_w = reg.grid_coords_to_world(g.max(axis=0)[None] + 1.0)[0]
    loc = {"low": lo_w + 0.3 * res, "high": hi_w - 0.3 * res, "inside": (lo_w + hi_w) / 2 + 0.37 * res}[corner]
    pose = a.camera_pose7
    a.update(pose, [], action=PlannedFind(["cup"], {"cup": loc}))
    b.update(pose, [])  # the same observation without the Find
    ratio = a.beliefs["cup"].prob_grid(0) / np.where(b.beliefs["cup"].prob_grid(0) > 0, b.beliefs["cup"].prob_grid(0), 1)
    mask = reg.region_mask() & (b.beliefs["cup"].prob_grid(0) > 0)
    cells = _box_cells(a, loc, 0.12)  # the cup's size
    inbox = np.zeros_like(mask)
    for k in cells:
        inbox[k] = True
    assert (inbox & mask).any()
    r_out = ratio[mask & ~inbox]
    assert np.allclose(r_out, r_out[0], rtol=1e-9)
    assert np.allclose(ratio[mask & inbox], 1e-3 * r_out[0], rtol=1e-9)
    assert np.allclose(b.beliefs["book"].prob_grid(0), a.beliefs["book"].prob_grid(0))


def test_an_update_after_every_target_is_found_observes_nothing():
    agent = _uniform_agent()
    summary = agent.update(agent.camera_pose7, [], objects_found=["cup", "book"])
    assert agent.done
    summary = agent.update(agent.camera_pose7, [])
    assert summary.num_visible == 0 and summary.visible_world.shape == (0, 3)
    assert summary.num_labeled == {"cup": 0, "book": 0}


def test_object_beliefs_default_to_the_ground_level():
    agent = _uniform_agent()
    default, ground = agent.object_beliefs(["cup"])["cup"], agent.object_beliefs(["cup"], level=0)["cup"]
    assert default.edge_m == pytest.approx(agent.region.res)
    assert np.array_equal(default.centers_world, ground.centers_world)
    assert np.array_equal(default.probs, ground.probs)


def test_greedy_at_the_best_node_moves_to_the_nearest_other_node_that_sees_the_cell():
    cfg = two_tables_config("occupancy")
    cfg["objects"] = [{"id": "cup", "size": 0.1, "prior": {"type": "groundtruth", "position": list(CUP)}}]
    start = np.array([0.8, -0.8, 1.2])
    probe = make_agent(cfg, pose=look_pose(start, start + np.array([1.0, 0.0, 0.0])))
    probe.set_planner(PlannerConfig(type="greedy"))
    first = probe.plan()
    assert isinstance(first, PlannedMove)
    agent = make_agent(cfg, pose=first.camera_pose7)  # start at the node nearest the cup that sees it
    agent.set_planner(PlannerConfig(type="greedy"))
    agent.prepare_planning()
    p = agent.problem
    cell = int(p.flat(agent.region.world_to_grid(np.array([CUP]))[0])[0])
    c = p.cell_center(cell)
    d = {n: float(np.linalg.norm(np.subtract(c, p.node_pos[n]))) for n in range(p.num_nodes)}
    here = agent.robot_node
    nodes = [n for n in range(p.num_nodes) if n == here or n not in p.unreachable]
    seeing = [n for n in nodes if p.visibility[n][cell]]
    assert min(seeing or nodes, key=lambda n: (d[n], n)) == here  # the scene: the robot stands at the goal
    others = [n for n in nodes if n != here]
    want = min([n for n in others if p.visibility[n][cell]] or others, key=lambda n: (d[n], n))
    assert min(others) != want  # the nearest other, not the lowest numbered
    second = agent.plan()
    assert isinstance(second, PlannedMove) and second.node_id == want


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_planners_report_empty_values_and_the_stats_keys_before_any_plan(name):
    planner = make_planner(PlannerConfig(type=name), np.random.default_rng(0))
    assert set(planner.last_stats) == {"num_sims", "planning_time_s", "max_depth", "stopped_early"}
    if hasattr(planner, "action_values"):
        assert planner.action_values() == {}


def test_a_find_names_the_most_probable_visible_cell_even_with_a_detection_elsewhere():
    """The cup's belief is all at its cell X (ground-truth prior), in view; the detection labels another
    visible cell Y. The Find names the cup at X: the most probable of the visible and labeled cells."""
    cfg = two_tables_config("occupancy")
    cfg["objects"] = [{"id": "cup", "size": 0.1, "prior": {"type": "groundtruth", "position": list(CUP)}}]
    start = np.array([-0.8, -2.0, 1.3])
    pose = look_pose(start, np.asarray(CUP))
    agent = make_agent(cfg, pose=pose)
    agent.set_planner(PlannerConfig(type="greedy"))
    x_key = agent.region.world_to_grid(np.array([CUP]))[0][0]
    vis, _ = agent.cameras["cup"].visible_keys(agent.region, agent.occupancy, agent.camera_pose7)
    assert (vis == x_key).all(axis=1).any()  # the scene: X in view
    others = vis[np.abs(vis - x_key).max(axis=1) >= 3]
    y_key = others[len(others) // 2]
    y = agent.region.grid_to_world(y_key[None])[0]
    agent.update(agent.camera_pose7, [Detection("cup", box_center=tuple(y), box_size=(0.05, 0.05, 0.05))])
    planned = agent.plan()
    assert isinstance(planned, PlannedFind) and planned.object_ids == ["cup"]
    assert np.allclose(planned.locations_world["cup"], agent.region.grid_to_world(x_key[None])[0])


def test_an_unknown_detection_label_is_named_with_the_searched_objects():
    agent = _uniform_agent()
    with pytest.raises(UnknownObjectError, match=r"^detection label 'zzz' is not a searched object \['cup', 'book'\]$"):
        agent.update(agent.camera_pose7, [Detection("zzz")])
