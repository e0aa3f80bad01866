"""Hierarchical search: the Greedy global level's place order (rate against a hand-computed
reference) and the learned stay model (the agent's record of its local searches against the 2D
masses and local move costs read independently in the test)."""

from __future__ import annotations

import numpy as np
import pytest
from hier_scene import START, floor_cloud, hier_config

from genmos.config import MotionConfig, PlannerConfig, RewardConfig, load_agent_config
from genmos.planner.agent import PlannedFind, PlannedMove
from genmos.planner.global_pomdp import (
    STAY,
    GlobalGreedy,
    GlobalPOUCT,
    GlobalProblem,
    GReward,
    GState,
)
from genmos.planner.hierarchical import HierarchicalAgent, PlannedStay


def _line_problem(stay_cost=None, stay_cost_s=5.0, p_stay=0.9):
    """Three places on a line, 8 x 8 columns, region side 1 (a place's region is its own column):
    0 at column (0, 0), 1 at (0, 3), 2 at (0, 7); edges 0-1, 1-2 of 3 m and 4 m."""
    cells = np.array([[0, 0], [0, 3], [0, 7]])
    dist = np.array([[0.0, 3.0, 7.0], [3.0, 0.0, 4.0], [7.0, 4.0, 0.0]])
    return GlobalProblem(8, cells, np.array([[0, 1], [1, 2]]), dist, 1, p_stay, RewardConfig(),
                         MotionConfig(linear_speed=0.5), stay_cost_s, 1, stay_cost=stay_cost)


def _probs(m0, m1, m2):
    p = np.full((8, 8), 1e-9)
    p[0, 0], p[0, 3], p[0, 7] = m0, m1, m2
    return [p / p.sum()]


def _rate_reference(masses, node, stay_cost, p_stay, step_cost=1.0, speed=0.5):
    """By hand: travel over the line's edges, each hop one step_cost + length / speed."""
    pos = [0.0, 3.0, 7.0]
    out = []
    for n, m in enumerate(masses):
        hops = abs(n - node)
        travel = 0.0 if n == node else hops * step_cost + abs(pos[n] - pos[node]) / speed
        out.append(p_stay * m / (travel + stay_cost))
    return np.array(out)


def _hcfg(order):
    return load_agent_config({"objects": [{"id": "a"}], "search": "hierarchical",
                              "search_region": {"region_size": [20.0, 15.0, 2.0], "octree_size": 32, "res": 0.1},
                              "hierarchical": {"greedy_order": order}}).hierarchical


def test_greedy_rate_order_takes_the_most_finds_per_cost_against_a_hand_reference():
    g = GlobalGreedy(_hcfg("rate"), 0.95, np.random.default_rng(0))
    for masses, node, stay_cost in [((0.1, 0.3, 0.6), 0, 6.0), ((0.1, 0.3, 0.6), 0, 60.0),
                                    ((0.5, 0.2, 0.3), 0, 6.0), ((0.2, 0.2, 0.6), 1, 6.0),
                                    ((0.3, 0.3, 0.4), 2, 100.0)]:
        prob = _line_problem(stay_cost=stay_cost)
        probs = _probs(*masses)
        m = np.array([probs[0][0, 0], probs[0][0, 3], probs[0][0, 7]])
        ref = _rate_reference(m, node, stay_cost, 0.9)
        a = g.plan(prob, probs, node=node, found=0, detected=0)
        assert np.allclose(g.last_scores, ref, rtol=1e-9)
        best = int(np.argmax(ref))
        if best == node:
            assert a is STAY
        else:  # one hop toward the best place along the line
            assert a.kind == "move" and a.node == node + int(np.sign(best - node))


def test_greedy_rate_order_differs_from_the_mass_order_where_the_reference_says_so():
    # the far place holds more mass, but at a low stay cost the near one gives more finds per cost
    prob = _line_problem(stay_cost=2.0)
    probs = _probs(0.05, 0.35, 0.6)
    ref = _rate_reference([0.05, 0.35, 0.6], 1, 2.0, 0.9)
    assert np.argmax(ref) == 1  # hand check: 0.315 / 2 > 0.54 / 11
    assert GlobalGreedy(_hcfg("rate"), 0.95, np.random.default_rng(0)).plan(prob, probs, 1, 0, 0) is STAY
    a = GlobalGreedy(_hcfg("mass"), 0.95, np.random.default_rng(0)).plan(prob, probs, 1, 0, 0)
    assert a.kind == "move" and a.node == 2


def test_global_model_charges_the_stay_cost_it_is_given():
    r = RewardConfig()
    default = _line_problem(stay_cost_s=7.0)
    s = GState(0, 0, (5,))
    assert GReward(default).sample(s, STAY, s) == -(r.step_cost + r.cost_per_s * 7.0)
    learned = _line_problem(stay_cost=23.5)
    assert GReward(learned).sample(s, STAY, s) == -23.5


def test_global_pouct_prefers_a_stay_cheap_enough_for_its_detection_probability():
    """Target certainly at place 0's column: a free, sure stay is planned; a stay costing far more
    than a find is worth (and detecting rarely) is not."""
    cfg = load_agent_config({"objects": [{"id": "a"}], "search": "hierarchical",
                             "search_region": {"region_size": [20.0, 15.0, 2.0], "octree_size": 32, "res": 0.1},
                             "hierarchical": {"num_sims": 400}}).hierarchical
    probs = _probs(1.0, 0.0, 0.0)
    cheap = _line_problem(stay_cost=1.0, p_stay=1.0)
    assert GlobalPOUCT(cfg, 0.95, np.random.default_rng(0)).plan(cheap, probs, 0, 0, 0) is STAY
    dear = _line_problem(stay_cost=500.0, p_stay=0.05)
    assert GlobalPOUCT(cfg, 0.95, np.random.default_rng(0)).plan(dear, probs, 0, 0, 0) is not STAY


# --- the learned stay model in the agent -----------------------------------------------------------
def _cfg(**h):
    return hier_config(**{"local_max_steps": 3, "stay_cost_s": 4.0, **h})


def _run_local_searches(agent, n_searches, max_steps=60):
    """Drive the agent with no detections; per local search: the costs of its local actions and the
    2D masses of its footprint at entry and exit, read from the agent's own level in the test."""
    searches, cur = [], None
    for _ in range(max_steps):
        was_local = agent.phase == "local"
        planned = agent.plan()
        if was_local and agent.phase != "local" and cur is not None:
            cur["m1"] = {oid: agent.level.mass_in(oid, *cur["box"]) for oid in cur["m0"]}
            searches.append(cur)
            cur = None
            if len(searches) >= n_searches:
                return searches
        if isinstance(planned, PlannedStay):
            agent.update_region(floor_cloud())
            lo, hi = agent.level.footprint_slices(planned.center_world, planned.size_m[0])
            cur = {"box": (lo, hi), "m0": {oid: agent.level.mass_in(oid, lo, hi) for oid in agent.local.object_ids},
                   "cost": 0.0}
            agent.update(agent.camera_pose7, [], action=planned)
        elif isinstance(planned, PlannedMove):
            if agent.phase == "local":
                cur["cost"] += planned.expected_cost
            agent.update(planned.camera_pose7, [], action=planned)
        else:
            assert isinstance(planned, PlannedFind)
            if agent.phase == "local":
                cur["cost"] += agent.config.reward.step_cost
            agent.update(agent.camera_pose7, [], objects_found=[], action=planned)
    return searches


def test_learned_stay_model_is_the_mean_of_the_local_searches_with_the_fixed_prior():
    agent = HierarchicalAgent(_cfg(stay_model="learned"), floor_cloud(), START)
    agent.set_planner(PlannerConfig(num_sims=30))
    pd = 0.9 * 0.9  # not used by the reference below except as the prior
    cost0 = agent.config.reward.step_cost + agent.config.reward.cost_per_s * 4.0
    assert agent.stay_model(pd) == (cost0, pd)  # no local search yet: the fixed values
    searches = _run_local_searches(agent, 2)
    assert len(searches) == 2
    assert np.allclose(agent.stay_costs, [s["cost"] for s in searches])
    qs = []
    for s in searches:
        for oid, m0 in s["m0"].items():
            m1 = s["m1"][oid]
            q = (m0 - m1) / (m0 * (1 - m1))  # m1 = m0 (1 - q) / (1 - m0 q), solved for q
            assert np.isclose(m1, m0 * (1 - q) / (1 - m0 * q))
            qs.append(min(max(q, 0.0), 1.0))
    assert np.allclose(agent.stay_detections, qs)
    assert all(0.0 < q < 1.0 for q in qs)  # looks with no detection lowered each region's mass
    cost, q = agent.stay_model(pd)
    assert np.isclose(cost, (cost0 + sum(s["cost"] for s in searches)) / 3)
    assert np.isclose(q, (pd + sum(qs)) / (1 + len(qs)))


def test_fixed_stay_model_ignores_the_local_searches():
    agent = HierarchicalAgent(_cfg(stay_model="fixed"), floor_cloud(), START)
    agent.set_planner(PlannerConfig(num_sims=30))
    _run_local_searches(agent, 1)
    assert len(agent.stay_costs) == 1
    r = agent.config.reward
    assert agent.stay_model(0.5) == (r.step_cost + r.cost_per_s * 4.0, 0.5)


@pytest.mark.parametrize("bad", [{"stay_model": "mean"}, {"greedy_order": "nearest"}])
def test_stay_model_and_greedy_order_are_validated(bad):
    from genmos.errors import InvalidConfigError

    with pytest.raises(InvalidConfigError, match=next(iter(bad))):
        _cfg(**bad)


def _wall_cloud():
    """The floor plus a 0.9 m high, 0.2 m thick bench back at y = 0.6: at 0.3 m cells it fills
    coarse voxels a 0.1 m look sees past."""
    xs, ys = np.meshgrid(np.arange(-3.0, 3.0, 0.05), np.arange(-1.5, 1.5, 0.05))
    floor = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, -0.02)], 1)
    bx, by, bz = np.meshgrid(np.arange(-2.6, -1.0, 0.05), np.arange(0.55, 0.75, 0.05), np.arange(0.0, 0.9, 0.05))
    back = np.stack([bx.ravel(), by.ravel(), bz.ravel()], 1)
    return np.concatenate([floor, back]).astype(np.float32)


def test_local_observations_project_down_exactly_onto_the_local_columns():
    """During local search the 2D belief of the local region's columns, normalised over them, is the
    local belief's column marginal (each local look's likelihood per column, independent of the
    coarse grid); the columns outside keep the coarse update."""
    agent = HierarchicalAgent(_cfg(local_max_steps=6), _wall_cloud(), START)
    agent.set_planner(PlannerConfig(num_sims=30))
    checked = 0
    for _ in range(40):
        planned = agent.plan()
        if isinstance(planned, PlannedStay):
            agent.update_region(_wall_cloud())
            agent.update(agent.camera_pose7, [], action=planned)
        elif isinstance(planned, PlannedMove):
            agent.update(planned.camera_pose7, [], action=planned)
        else:
            agent.update(agent.camera_pose7, [], objects_found=[], action=planned)
        if agent.phase != "local":
            continue
        loc = agent.local
        keys = np.argwhere(loc.region.region_mask())
        cols, ok = agent.level.column_of(loc.region.grid_to_world(keys))
        S2 = agent.region.octree_size
        for oid in loc.object_ids:
            p3 = loc.beliefs[oid].prob_grid(0)[keys[:, 0], keys[:, 1], keys[:, 2]]
            marg = np.bincount(cols[ok, 0] * S2 + cols[ok, 1], weights=p3[ok], minlength=S2 * S2).reshape(S2, S2)
            inside = marg > 0
            p2 = agent.beliefs[oid].p
            assert np.allclose(p2[inside] / p2[inside].sum(), marg[inside] / marg[inside].sum(), rtol=1e-9, atol=1e-15)
            checked += 1
        if checked >= 8:
            break
    assert checked >= 8


@pytest.mark.parametrize("order", ["mass", "rate"])
def test_greedy_ignores_a_place_marked_unreachable(order):
    """The most probable place 2 is unreachable (an aborted move): Greedy goes for the best
    reachable place and stays there instead of shuttling between 0 and 1."""
    cells = np.array([[0, 0], [0, 3], [0, 7]])
    dist = np.array([[0.0, 3.0, 7.0], [3.0, 0.0, 4.0], [7.0, 4.0, 0.0]])
    prob = GlobalProblem(8, cells, np.array([[0, 1], [1, 2]]), dist, 1, 0.9, RewardConfig(),
                         MotionConfig(linear_speed=0.5), 5.0, 1, unreachable={2}, stay_cost=2.0)
    probs = _probs(0.05, 0.3, 0.65)
    g = GlobalGreedy(_hcfg(order), 0.95, np.random.default_rng(0))
    a = g.plan(prob, probs, node=0, found=0, detected=0)
    assert a.kind == "move" and a.node == 1
    assert g.plan(prob, probs, node=1, found=0, detected=0) is STAY


def test_coarse_local_projection_updates_the_local_columns_like_the_global_level():
    """local_projection: coarse: during local search the 2D belief takes exactly the coarse update
    (a second GlobalLevel fed the same poses, in the test, is the reference)."""
    from genmos.octree.observation import build_observations
    from genmos.planner.global2d import GlobalLevel

    cfg = _cfg(local_projection="coarse", local_max_steps=4)
    agent = HierarchicalAgent(cfg, _wall_cloud(), START)
    agent.set_planner(PlannerConfig(num_sims=30))
    ref = GlobalLevel(cfg, _wall_cloud())
    local_steps = 0
    for _ in range(25):
        planned = agent.plan()
        if isinstance(planned, PlannedStay):
            agent.update_region(_wall_cloud())
            ref.insert(_wall_cloud())
            pose = agent.camera_pose7
        elif isinstance(planned, PlannedMove):
            pose = planned.camera_pose7
        else:
            pose = agent.camera_pose7
        local_steps += agent.phase == "local"
        unfound = [o for o in agent.object_ids if o not in agent.found]
        obs = build_observations(ref.region, ref.occupancy, {o: agent.cameras[o] for o in unfound}, pose, [],
                                 occlusion=True)
        ref.observe(obs, agent.likelihoods)
        agent.update(pose, [], objects_found=[], action=planned)
        for oid in unfound:
            assert np.allclose(agent.beliefs[oid].p, ref.beliefs[oid].p, rtol=1e-9, atol=1e-15)
    assert local_steps >= 3
