"""Planner contract and POUCT behaviour on small box scenes."""

from __future__ import annotations

import numpy as np
import pytest
from planner_contract import assert_planner_contract
from planner_helpers import make_agent, run_search, true_detections, two_tables_config

from genmos.config import PlannerConfig
from genmos.errors import PlannerNotSetError
from genmos.planner.agent import PlannedFind, PlannedMove, look_pose
from genmos.planner.planners import PLANNERS, make_planner

CUP = (-0.8, -0.8, 0.8)  # on table 1
BOOK = (0.8, 0.7, 0.8)  # on table 2


def _cfg(prior="occupancy", **kw):
    cfg = two_tables_config(prior)
    cfg.update(kw)
    return cfg


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_planner_contract(name):
    assert_planner_contract(name, lambda: make_agent(_cfg()))


def test_pouct_contract_with_random_rollout():
    assert_planner_contract("pouct", lambda: make_agent(_cfg()), rollout_policy="random")


def test_plan_before_set_planner_is_refused():
    agent = make_agent(_cfg())
    with pytest.raises(PlannerNotSetError):
        agent.plan()


def test_unknown_planner_type_is_rejected():
    from genmos.errors import InvalidConfigError

    cfg = PlannerConfig().model_copy(update={"type": "nope"})
    with pytest.raises(InvalidConfigError):
        make_planner(cfg, np.random.default_rng(0))


def _gt_agent(position, pose7, objects=("cup",)):
    cfg = _cfg()
    cfg["objects"] = [{"id": o, "size": 0.1, "prior": {"type": "groundtruth", "position": list(position)}}
                      for o in objects]
    return make_agent(cfg, pose=pose7)


def test_pouct_finds_when_belief_is_in_view():
    # (deliberately changed: Find is legal only right after a detection, so the camera first
    # observes; before, POUCT declared from the prior alone)
    start = np.array([0.8, -0.8, 1.2])
    agent = _gt_agent(BOOK, look_pose(start, BOOK))
    dets = true_detections(agent, {"cup": BOOK}, agent.camera_pose7)
    assert dets, "scene: the cell must be visible"
    agent.set_planner(PlannerConfig(num_sims=300))
    assert not isinstance(agent.plan(), PlannedFind)  # nothing detected yet: look first
    agent.update(agent.camera_pose7, dets)
    planned = agent.plan()
    assert isinstance(planned, PlannedFind)
    assert planned.object_ids == ["cup"]
    np.testing.assert_allclose(planned.locations_world["cup"], BOOK, atol=0.1)


def test_pouct_moves_to_a_node_that_sees_the_belief():
    # camera looks away from the target: it must move (or turn) to a node that sees the cup's cell
    start = np.array([0.8, -0.8, 1.2])
    agent = _gt_agent(CUP, look_pose(start, start + np.array([1.0, 0.0, 0.0])))
    assert not true_detections(agent, {"cup": CUP}, agent.camera_pose7)
    agent.set_planner(PlannerConfig(num_sims=400))
    planned = agent.plan()
    assert isinstance(planned, PlannedMove)
    p = agent.problem
    cell = int(p.flat(agent.region.world_to_grid(np.array([CUP]))[0])[0])
    assert p.visibility[planned.node_id][cell]
    # executing the move, the camera sees the cup; then POUCT declares it
    dets = true_detections(agent, {"cup": CUP}, planned.camera_pose7)
    assert dets
    agent.update(planned.camera_pose7, dets, action=planned)
    assert isinstance(agent.plan(), PlannedFind)


def test_pouct_finds_two_objects_without_oscillating():
    agent = make_agent(_cfg(prior="uniform", seed=3))
    agent.set_planner(PlannerConfig(num_sims=300))
    found, actions = run_search(agent, {"cup": CUP, "book": BOOK}, max_steps=40)
    assert sorted(found) == ["book", "cup"], [a.action.name for a in actions]
    assert agent.done
    # no endless two-node oscillation: no A-B-A-B-A-B run of moves
    nodes = [a.node_id for a in actions if isinstance(a, PlannedMove)]
    for i in range(len(nodes) - 5):
        w = nodes[i : i + 6]
        assert not (len(set(w)) == 2 and w[0::2] == [w[0]] * 3 and w[1::2] == [w[1]] * 3), nodes


@pytest.mark.parametrize("name", ["greedy", "random"])
def test_baselines_find_when_detected(name):
    start = np.array([0.8, -0.8, 1.2])
    agent = _gt_agent(BOOK, look_pose(start, start + np.array([1.0, 0.0, 0.0])))
    agent.set_planner(PlannerConfig(type=name))
    planned = agent.plan()
    assert isinstance(planned, PlannedMove)  # nothing detected yet
    pose = look_pose(start, BOOK)
    agent.update(pose, true_detections(agent, {"cup": BOOK}, pose), action=planned)
    assert isinstance(agent.plan(), PlannedFind)


def test_greedy_heads_for_the_highest_belief():
    start = np.array([0.8, -0.8, 1.2])
    agent = _gt_agent(CUP, look_pose(start, start + np.array([1.0, 0.0, 0.0])))
    agent.set_planner(PlannerConfig(type="greedy"))
    found, actions = run_search(agent, {"cup": CUP}, max_steps=12)
    assert found == ["cup"], [a.action.name for a in actions]


def test_pouct_plans_each_step_on_a_fresh_tree_with_the_new_views():
    # (deliberately changed: the tree used to be kept between steps; the look directions now
    # follow the belief, so the old tree's states describe views the robot no longer has)
    agent = make_agent(_cfg(prior="uniform"))
    agent.set_planner(PlannerConfig(num_sims=200))
    planned = agent.plan()
    assert isinstance(planned, PlannedMove)
    first = agent.planner._searches[0].agent.tree
    views_before = [list(v) for v in agent.problem.views]
    agent.update(planned.camera_pose7, [], action=planned)
    agent.plan()
    tree = agent.planner._searches[0].agent.tree
    assert tree is not first and tree.num_visits <= 200
    assert [list(v) for v in agent.problem.views] != views_before


def test_greedy_moves_straight_to_the_node_nearest_the_best_cell():
    start = np.array([0.8, -0.8, 1.2])
    agent = _gt_agent(CUP, look_pose(start, start + np.array([1.0, 0.0, 0.0])))
    agent.set_planner(PlannerConfig(type="greedy"))
    planned = agent.plan()
    assert isinstance(planned, PlannedMove)
    p = agent.problem
    cell = int(p.flat(agent.region.world_to_grid(np.array([CUP]))[0])[0])
    c = p.cell_center(cell)
    seeing = [n for n in range(p.num_nodes) if p.visibility[n][cell]]
    assert seeing, "scene: some node must see the cup"
    best = min(seeing, key=lambda n: (np.linalg.norm(np.subtract(c, p.node_pos[n])), n))
    if best == agent.robot_node:
        assert planned.node_id != agent.robot_node and p.visibility[planned.node_id][cell]
    else:
        assert planned.node_id == best  # not one hop along a path: the goal itself


def test_random_draws_uniformly_from_the_other_nodes():
    from scipy.stats import chisquare

    agent = make_agent(_cfg(prior="uniform"))
    agent.set_planner(PlannerConfig(type="random"))
    agent.prepare_planning()
    n, here = agent.problem.num_nodes, agent.robot_node
    assert n >= 4
    draws = [agent.planner._move(agent).node for _ in range(200 * (n - 1))]
    counts = np.bincount(draws, minlength=n)
    assert counts[here] == 0
    others = np.delete(counts, here)
    assert (others > 0).all()
    assert chisquare(others).pvalue > 1e-3  # seeded: deterministic
