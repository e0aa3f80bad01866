"""``assert_planner_contract``: what every planner must do (POMDPTools-style solver contract)."""

from __future__ import annotations

import numpy as np
import pytest

from genmos.config import PlannerConfig
from genmos.errors import SearchFinishedError
from genmos.planner.agent import PlannedFind, PlannedMove

SEARCH_PLANNERS = ("pouct", "mr-pouct")  # tree search: a simulation budget, look directions


def _legal(agent, planned, any_node: bool = False) -> None:
    """A search planner picks one of the legal actions at the robot's node (Find, a look there,
    a Move per ``move_to``); the baselines (``any_node``) move to any graph node, as the thesis'
    Greedy and Random do."""
    legal = agent.problem.all_actions if any_node else agent.problem.actions[agent.robot_node]
    assert planned.action in legal
    assert set(planned.stats) >= {"num_sims", "planning_time_s", "max_depth"}
    if isinstance(planned, PlannedMove):
        assert 0 <= planned.node_id < agent.graph.num_nodes
        np.testing.assert_allclose(planned.camera_pose7[:3], agent.graph.positions_world[planned.node_id])
        assert abs(np.linalg.norm(planned.camera_pose7[3:]) - 1.0) < 1e-9
        assert planned.expected_cost >= agent.reward.step_cost
    else:
        assert isinstance(planned, PlannedFind)
        assert planned.object_ids and set(planned.object_ids) <= set(agent.object_ids) - set(agent.found)
        assert set(planned.locations_world) == set(planned.object_ids)


def _sequence(make_agent, planner_cfg: PlannerConfig, steps: int) -> list[str]:
    agent = make_agent()
    agent.set_planner(planner_cfg)
    names = []
    for _ in range(steps):
        p = agent.plan()
        names.append(p.action.name)
        pose = p.camera_pose7 if isinstance(p, PlannedMove) else agent.camera_pose7
        agent.update(pose, [], action=p)
    return names


def assert_planner_contract(planner_name: str, make_agent, num_sims: int = 64, rollout_policy: str = "heuristic") -> None:
    """``make_agent()`` returns a fresh SearchAgent with at least one unfound target (same seed each call).

    Checks: a legal action with stats; the budget (num_sims exactly for a search planner
    without early stop, at most num_sims with it; a cancel callback stops it after one
    chunk); determinism under a seed; SearchFinishedError once every target is found
    (agent and planner level).
    """
    search = planner_name in SEARCH_PLANNERS
    cfg = PlannerConfig(type=planner_name, num_sims=num_sims, max_depth=6, rollout_policy=rollout_policy,
                        stop_stable=0)
    agent = make_agent()
    agent.set_planner(cfg)
    assert agent.has_planner
    planned = agent.plan()
    _legal(agent, planned, any_node=not search)
    if search:
        assert planned.stats["num_sims"] == num_sims
        assert 1 <= planned.stats["max_depth"] <= cfg.max_depth + 1
        # early stop on: never more than the budget, at least min_sims (or the budget)
        agent.set_planner(cfg.model_copy(update={"stop_stable": 1, "min_sims": 16, "check_sims": 16}))
        planned = agent.plan()
        _legal(agent, planned, any_node=False)
        assert 16 <= planned.stats["num_sims"] <= num_sims
        # time budget mode with a cancel callback that fires at the first poll
        agent.set_planner(PlannerConfig(type=planner_name, planning_time=600.0, rollout_policy=rollout_policy))
        calls = []
        planned = agent.plan(cancel=lambda: calls.append(1) or True)
        _legal(agent, planned, any_node=False)
        assert len(calls) == 1 and 0 < planned.stats["num_sims"]
    else:
        assert planned.stats["num_sims"] == 0
    # deterministic under the config seed
    assert _sequence(make_agent, cfg, 3) == _sequence(make_agent, cfg, 3)
    # never plans after all targets are found
    agent = make_agent()
    agent.set_planner(cfg)
    agent.update(agent.camera_pose7, [], objects_found=agent.object_ids)
    assert agent.done
    with pytest.raises(SearchFinishedError):
        agent.plan()
    with pytest.raises(SearchFinishedError):
        agent.planner.plan(agent)
