"""MR-POUCT: abstract problems at coarser octree levels and the planner over a loopback server."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from planner_helpers import (
    TWO_TABLES_BOXES,
    box_cloud,
    make_agent,
    two_tables_config,
    two_tables_start,
)

from genmos.config import PlannerConfig
from genmos.planner.multires import AbstractSearchProblem, MRPOUCTPlanner
from genmos.planner.planners import PLANNERS


def _agent(**kw):
    cfg = two_tables_config("occupancy")
    cfg.update(kw)
    return make_agent(cfg)


def test_mr_pouct_is_registered():
    # (the planner contract runs for every registered type in test_planner_planners.py)
    assert PLANNERS["mr-pouct"](PlannerConfig(type="mr-pouct"), np.random.default_rng(0)).name == "mr-pouct"


def test_abstract_in_view_is_the_belief_weighted_majority_of_ground_cells():
    agent = _agent()
    agent.set_planner(PlannerConfig(type="mr-pouct", num_sims=30))
    agent.plan()
    ground = agent.problem
    beliefs = agent.planning_beliefs()
    S = ground.size
    for level in (1, 2):
        ab = AbstractSearchProblem(ground, level, beliefs)
        assert ab.size == S >> level and ab.actions is ground.actions
        node, view = 1, ground.views[1][0]
        table = np.frombuffer(ab.in_view_table(node, view, 0), dtype=np.uint8)
        # brute force: every ground cell through the ground model, weighted by the belief
        g = beliefs[0].prob_grid(0).ravel()
        inside = np.array([ground.in_view(node, view, 0, c) for c in range(S**3)])
        keys = np.stack(np.unravel_index(np.arange(S**3), (S, S, S)), axis=1) >> level
        coarse = ((keys[:, 0] * ab.size) + keys[:, 1]) * ab.size + keys[:, 2]
        num = np.bincount(coarse, weights=g * inside, minlength=ab.size**3)
        den = np.bincount(coarse, weights=g, minlength=ab.size**3)
        uni = np.bincount(coarse, weights=inside, minlength=ab.size**3) / 8**level
        frac = np.where(den > 0, num / np.where(den > 0, den, 1), uni)
        clear = np.abs(frac - 0.5) > 1e-9  # exact halves are rounding-dependent
        assert clear.mean() > 0.9
        np.testing.assert_array_equal(table[clear], (frac[clear] >= 0.5).astype(np.uint8))
        assert table.any() and not table.all()
        cells = np.flatnonzero(table)[:5]
        assert all(ab.in_view(node, view, 0, int(c)) for c in cells)
    with pytest.raises(ValueError):
        AbstractSearchProblem(ground, 0, beliefs)


def test_mr_pouct_picks_the_highest_value_root_action_over_its_levels():
    agent = _agent(seed=3)
    cfg = PlannerConfig(type="mr-pouct", num_sims=150, mr_levels=(0, 1, 2), stop_stable=0, one_step_tiebreak=False)
    agent.set_planner(cfg)
    planned = agent.plan()
    pl = agent.planner
    assert isinstance(pl, MRPOUCTPlanner) and [s.agent.belief.p.level for s in pl._searches] == [0, 1, 2]
    assert [s.sims for s in pl._searches] == [50, 50, 50]
    best = max(((q.value, a) for s in pl._searches for a, q in s.agent.tree.children.items() if q.num_visits),
               key=lambda t: t[0])
    assert planned.action == best[1]
    # levels above the octree's top are dropped, level 0 alone is POUCT's problem
    agent.set_planner(cfg.model_copy(update={"mr_levels": (0,)}))
    agent.plan()
    assert [s.agent.belief.p for s in agent.planner._searches] == [agent.problem]


def test_mr_pouct_over_a_loopback_server():
    from genmos.client.client import GenMOSClient
    from genmos.client.types import Find, MoveViewpoint
    from genmos.server.app import ServerSettings, create_server

    cfg = two_tables_config("occupancy")
    srv, port = create_server(ServerSettings(port=0, max_workers=4, listen_poll_s=0.2))
    try:
        c = GenMOSClient(f"127.0.0.1:{port}", timeout=60.0)
        start = two_tables_start()
        c.create_agent("mr", yaml.safe_dump(cfg))
        c.update_search_region("mr", box_cloud(TWO_TABLES_BOXES), start)
        assert c.create_planner("mr", type="mr-pouct", num_sims=60) == "mr-pouct"
        c.process_observation("mr", start)
        action = c.plan_action("mr")
        assert isinstance(action, (MoveViewpoint, Find))
        assert action.stats["num_sims"] <= 60
        c.reset()
        c.close()
    finally:
        srv.stop(0)
