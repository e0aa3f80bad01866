"""The planning model matches execution: look directions, visibility range, costs in seconds,
adaptive budgets, Greedy's seeded tie-break (issue 9). Budgets are simulation counts."""

from __future__ import annotations

import random

import numpy as np
import pytest
from planner_helpers import make_agent, two_tables_config
from scipy.spatial.transform import Rotation

from genmos.config import PlannerConfig, load_agent_config
from genmos.errors import InvalidConfigError
from genmos.planner.agent import PlannedFind, PlannedMove, look_pose
from genmos.planner.planners import best_cell
from genmos.planner.pomdp import MosState, MosTransitionModel
from genmos.planner.view_graph import node_visibility, rays_visible

CUP = (-0.8, -0.8, 0.8)
BOOK = (0.8, 0.7, 0.8)  # on table 2, in view from START
START = np.array([0.8, -0.8, 1.2])


def _cfg(prior="occupancy", **kw):
    cfg = two_tables_config(prior)
    cfg.update(kw)
    return cfg


def _model_view_world(agent, action):
    """World rotation matrix of the view the model's transition assumes after ``action``."""
    p = agent.problem
    root = MosState(agent.robot_node, agent.robot_view, agent.found_mask, tuple(0 for _ in agent.object_ids))
    s2 = MosTransitionModel(p).sample(root, action)
    return agent.region.R @ s2.view.matrix()


@pytest.mark.parametrize("name", ["pouct", "greedy"])
def test_executed_move_turns_the_camera_as_the_model_assumed(name):
    agent = make_agent(_cfg(prior="uniform", seed=2))
    agent.set_planner(PlannerConfig(type=name, num_sims=64))
    moves = 0
    for _ in range(3):
        planned = agent.plan()
        if isinstance(planned, PlannedMove):
            moves += 1
            executed = Rotation.from_quat(planned.camera_pose7[3:]).as_matrix()
            np.testing.assert_allclose(executed, _model_view_world(agent, planned.action), atol=1e-9)
            # and the model's view does not depend on where the hidden targets are
            p = agent.problem
            T = MosTransitionModel(p)
            views = {T.sample(MosState(agent.robot_node, agent.robot_view, 0, (c, c + 7)), planned.action).view
                     for c in (0, 100, 5000, 20000)}
            assert len(views) == 1
            agent.update(planned.camera_pose7, [], action=planned)
        else:
            agent.update(agent.camera_pose7, [], action=planned)
    assert moves >= 2


def _brute_visibility(agent, position, far, near, occlusion):
    S = agent.region.octree_size
    keys = np.stack(np.unravel_index(np.arange(S**3), (S, S, S)), axis=1)
    origin = agent.region.world_to_grid_coords(np.asarray(position, float)[None])[0]
    d = np.linalg.norm((keys + 0.5 - origin) * agent.region.res, axis=1)
    ok = (d >= near) & (d <= far) & agent.region.region_mask().ravel()
    if occlusion:
        idx = np.flatnonzero(ok)
        ok[idx] = rays_visible(agent.occupancy, np.repeat(origin[None], idx.size, axis=0), keys[idx])
    return ok


@pytest.mark.parametrize("occlusion", [False, True])
def test_node_visibility_is_the_range_ball_against_brute_force(occlusion):
    agent = make_agent(_cfg())
    pos = agent.graph.positions_world[1]
    far, near = 1.0, 0.2
    vis = np.frombuffer(node_visibility(agent.region, agent.occupancy, pos, far, occlusion=occlusion, near_m=near),
                        dtype=np.uint8).astype(bool)
    ref = _brute_visibility(agent, pos, far, near, occlusion)
    if occlusion:
        # the six frustum casts and one ray per cell agree except on grazing rays along voxel faces
        assert (vis != ref).sum() <= 0.01 * ref.sum()
        assert not (vis & ~_brute_visibility(agent, pos, far, near, False)).any()  # never beyond the range
    else:
        np.testing.assert_array_equal(vis, ref)


def test_move_cost_is_seconds_at_the_configured_speeds():
    agent = make_agent(_cfg(prior="uniform", motion={"linear_speed": 0.4, "angular_speed": 0.5},
                            reward={"cost_per_s": 2.0, "step_cost": 0.5}))
    agent.set_planner(PlannerConfig(type="random"))
    planned = agent.plan()
    assert isinstance(planned, PlannedMove)
    before = agent.camera_pose7
    dist = np.linalg.norm(planned.camera_pose7[:3] - before[:3])
    rot = (Rotation.from_quat(before[3:]).inv() * Rotation.from_quat(planned.camera_pose7[3:])).magnitude()
    assert planned.expected_cost == pytest.approx(0.5 + 2.0 * (dist / 0.4 + rot / 0.5), rel=1e-6)


@pytest.mark.parametrize("bad", [{"motion": {"linear_speed": 0}}, {"motion": {"angular_speed": -1}},
                                 {"motion": {"warp": 1}}, {"reward": {"cost_per_s": -1}},
                                 {"reward": {"cost_per_m": 1}}, {"planner": {"look_directions": 0}},
                                 {"planner": {"mr_levels": [1, 1]}}, {"planner": {"move_to": "far"}},
                                 {"planner": {"stop_stable": -1}}, {"planner": {"type": "mrpouct"}}])
def test_motion_and_planner_keys_are_validated(bad):
    cfg = {"objects": [{"id": "cup"}], **bad}
    key = next(iter(bad)) + "." + next(iter(next(iter(bad.values()))))
    with pytest.raises(InvalidConfigError, match=key.replace(".", r"\.")):
        load_agent_config(cfg)


def _gt_agent(position, pose7):
    cfg = _cfg()
    cfg["objects"] = [{"id": "cup", "size": 0.1, "prior": {"type": "groundtruth", "position": list(position)}}]
    return make_agent(cfg, pose=pose7)


def _two_sided(values, seed, **budget):
    """A real SearchProblem + OctreeBelief (8^3): the robot at node 0 between node 1 (left) and
    node 2 (right), each with one look along its side; the planner's documented inputs."""
    from types import SimpleNamespace

    from genmos.config import RewardConfig
    from genmos.octree.belief import OctreeBelief
    from genmos.planner.planners import POUCTPlanner
    from genmos.planner.pomdp import CameraModel, SearchProblem, View

    S = 8
    nodes = [(4.0, 4.0, 4.0), (1.5, 4.0, 4.0), (6.5, 4.0, 4.0)]
    vis = [bytearray([1]) * S**3] * 3
    p = SearchProblem(S, nodes, [[1, 2], [0], [0]], vis, [CameraModel(60.0, 1.0, 0.5, 3.0, 0.9)], RewardConfig(),
                      0.1, random.Random(0))
    left, right = View.toward(-1, 0, 0), View.toward(1, 0, 0)
    views = [[left, right], [left], [right]]
    belief = OctreeBelief(S, values=values)
    prob = belief.prob_grid(0).ravel()
    # masses[n][k]: the belief each view sees (as the agent computes them before planning)
    masses = [[[sum(float(prob[c]) for c in range(S**3) if p.in_view(n, v, 0, c))] for v in vs]
              for n, vs in enumerate(views)]
    p.set_views(views, masses)
    agent = SimpleNamespace(problem=p, planning_beliefs=lambda: [belief], robot_node=0,
                            robot_view=View.toward(0, 1, 0), found_mask=0, last_detected=0, done=False)
    planner = POUCTPlanner(PlannerConfig(**budget), np.random.default_rng(seed))
    return planner.plan(agent), planner.last_stats


@pytest.mark.parametrize("rollout", ["target", "sequence"])
def test_early_stop_is_cheap_when_clear_and_uses_the_budget_when_not(rollout):
    budget = {"num_sims": 3000, "min_sims": 64, "check_sims": 32, "stop_stable": 2, "rollout_policy": rollout}
    clear, balanced = np.zeros((8, 8, 8)), np.zeros((8, 8, 8))
    clear[6, 4, 4] = 1  # right of the robot, in its right look
    balanced[0, 4, 4] = balanced[7, 4, 4] = 1  # as far left as right: two equal moves
    used_clear, used_balanced = [], []
    for seed in range(3):
        a, st = _two_sided(clear, seed, **budget)
        assert a.name == "move-0-look1" and st["stopped_early"]
        used_clear.append(st["num_sims"])
        a, st = _two_sided(balanced, seed, **budget)
        assert a.name in ("move-1", "move-2")
        used_balanced.append(st["num_sims"])
    # clear: a few checkpoints after min_sims (the runner-up's value is the sequence's one step later
    # with the leaf value, so the gap takes a few more chunks to show than with the rollout)
    assert max(used_clear) <= 64 + (4 if rollout == "target" else 8) * 32
    assert sum(used_balanced) >= 4 * sum(used_clear)
    # counts only: the same seed uses the same simulations
    assert _two_sided(balanced, 1, **budget)[1]["num_sims"] == used_balanced[1]
    # stop_stable 0: always the whole budget
    assert _two_sided(clear, 0, **{**budget, "stop_stable": 0})[1]["num_sims"] == 3000


def test_find_right_after_a_detection_stops_early_on_a_real_agent():
    from planner_helpers import true_detections

    agent = _gt_agent(BOOK, look_pose(START, BOOK))
    dets = true_detections(agent, {"cup": BOOK}, agent.camera_pose7)
    assert dets, "scene: the book's cell must be visible"
    agent.update(agent.camera_pose7, dets)
    agent.set_planner(PlannerConfig(num_sims=3000, min_sims=64, check_sims=32))
    planned = agent.plan()
    assert isinstance(planned, PlannedFind)
    assert planned.stats["stopped_early"] and planned.stats["num_sims"] <= 64 + 2 * 32


def test_greedy_breaks_ties_uniformly_under_the_seed():
    from scipy.stats import chisquare

    agent = make_agent(_cfg(prior="uniform"))
    agent.prepare_planning()
    S = agent.region.octree_size
    g = agent.beliefs["cup"].prob_grid(0).ravel()
    tied = np.flatnonzero(g >= g.max() * (1 - 1e-9))
    assert tied.size > 1000  # uniform prior: every cell of G* ties
    rnd = random.Random(5)
    draws = np.array([best_cell(agent, rnd) for _ in range(300)])
    assert np.isin(draws, tied).all()
    keys = np.stack(np.unravel_index(draws, (S, S, S)), axis=1)
    octant = ((keys[:, 0] >= S // 2) * 4 + (keys[:, 1] >= S // 2) * 2 + (keys[:, 2] >= S // 2)).astype(int)
    t_keys = np.stack(np.unravel_index(tied, (S, S, S)), axis=1)
    t_oct = (t_keys[:, 0] >= S // 2) * 4 + (t_keys[:, 1] >= S // 2) * 2 + (t_keys[:, 2] >= S // 2)
    expected = np.bincount(t_oct, minlength=8) / tied.size * draws.size
    observed = np.bincount(octant, minlength=8)
    keep = expected > 0
    assert chisquare(observed[keep], expected[keep]).pvalue > 1e-3  # seeded: deterministic
    assert len(set(draws.tolist())) > 250  # not a fixed cell
    # the same seed draws the same cells; the planner's own generator is seeded from the config
    assert [best_cell(agent, random.Random(5)) for _ in range(3)] == [best_cell(agent, random.Random(5))] * 3
    a, b = make_agent(_cfg(prior="uniform", seed=4)), make_agent(_cfg(prior="uniform", seed=4))
    for x in (a, b):
        x.set_planner(PlannerConfig(type="greedy"))
    assert [a.plan().node_id for _ in range(3)] == [b.plan().node_id for _ in range(3)]


def test_no_second_find_right_after_a_find_that_found_nothing():
    from planner_helpers import true_detections

    agent = _gt_agent(BOOK, look_pose(START, BOOK))
    dets = true_detections(agent, {"cup": BOOK}, agent.camera_pose7)
    agent.update(agent.camera_pose7, dets)
    agent.set_planner(PlannerConfig(num_sims=200))
    planned = agent.plan()
    assert isinstance(planned, PlannedFind)
    # the robot reports the Find wrong (e.g. a wrong location) and still sees the target
    agent.update(agent.camera_pose7, dets, objects_found=[], action=planned)
    again = agent.plan()
    assert isinstance(again, PlannedMove)  # look again (or elsewhere) before declaring again
    agent.update(again.camera_pose7, true_detections(agent, {"cup": BOOK}, again.camera_pose7), action=again)
    assert not agent._last_find_failed  # a Move clears the block


def test_a_find_the_robot_rejects_lowers_the_belief_at_the_declared_location():
    from planner_helpers import true_detections

    agent = make_agent(_cfg(prior="uniform"), pose=look_pose(START, BOOK))
    agent.update(agent.camera_pose7, true_detections(agent, {"cup": BOOK}, agent.camera_pose7))
    agent.set_planner(PlannerConfig(num_sims=100))
    planned = agent.plan()
    if not isinstance(planned, PlannedFind):  # scene: build the Find the robot will reject
        from genmos.planner.agent import PlannedFind as PF
        ids, locs = agent._find_targets()
        planned = PF(ids, locs, {}, None)
    oid = planned.object_ids[0]
    loc = planned.locations_world[oid]
    key = agent.region.world_to_grid(np.asarray(loc)[None])[0]
    before = float(agent.beliefs[oid].prob(key)[0])
    far = agent.region.world_to_grid(np.array([[-1.0, 1.0, 0.3]]))[0]
    far_before = float(agent.beliefs[oid].prob(far)[0])
    agent.update(agent.camera_pose7, [], objects_found=[], action=planned)  # rejected
    after = float(agent.beliefs[oid].prob(key)[0])
    far_after = float(agent.beliefs[oid].prob(far)[0])
    assert after < 0.1 * before and far_after > far_before  # mass moved away from the declared cell
    # the 1e-3 factor, and the miss: the detection proved the cell visible from this node (the book's
    # own points hide it in the occupancy), so the look that saw nothing there also takes beta
    k0 = np.asarray(key).reshape(-1, 3)[0]
    flat = (k0[0] * 32 + k0[1]) * 32 + k0[2]
    proven = agent._proven[agent._position_key(agent.graph.positions_world[agent.robot_node])]
    assert flat in proven
    beta = agent.likelihoods[oid][1]
    assert after / far_after == pytest.approx(1e-3 * beta * before / far_before, rel=1e-6)


def test_flat_root_takes_the_move_of_best_one_step_value():
    """One target, equally likely in two cells, one seen by node 1's view, one by node 2's, both
    0.25 m away; node 2's view (straight up) needs the larger turn. With every root Move within the
    gap, the tie-break takes the Move of higher one-step value; without it, the tree's argmax."""
    from types import SimpleNamespace

    from genmos.config import RewardConfig
    from genmos.octree.belief import OctreeBelief
    from genmos.planner.planners import POUCTPlanner, one_step_value
    from genmos.planner.pomdp import CameraModel, SearchProblem, View

    S = 8
    nodes = [(4.0, 4.0, 4.0), (1.5, 4.0, 4.0), (4.0, 4.0, 6.5)]
    p = SearchProblem(S, nodes, [[1, 2], [0], [0]], [bytearray([1]) * S**3] * 3,
                      [CameraModel(60.0, 1.0, 0.5, 3.0, 0.9)], RewardConfig(), 0.1, random.Random(0))
    left, up = View.toward(-1, 0, 0), View.toward(0, 0, 1)
    values = np.zeros((S, S, S))
    values[0, 4, 4] = values[4, 4, 7] = 1.0
    belief = OctreeBelief(S, values=values)
    prob = belief.prob_grid(0).ravel()
    views = [[View.toward(0, 1, 0)], [left], [up]]
    masses = [[[sum(float(prob[c]) for c in range(S**3) if p.in_view(n, v, 0, c))] for v in vs]
              for n, vs in enumerate(views)]
    assert masses[1][0][0] == pytest.approx(0.5) and masses[2][0][0] == pytest.approx(0.5)
    p.set_views(views, masses)
    agent = SimpleNamespace(problem=p, planning_beliefs=lambda: [belief], robot_node=0, robot_view=views[0][0],
                            found_mask=0, last_detected=0, done=False)
    one = {n: one_step_value(p, 0, views[0][0], 0, p.move_action(n), 0.95) for n in (1, 2)}
    assert one[1] > one[2]  # same mass and distance, smaller turn
    for seed in range(4):
        wide = POUCTPlanner(PlannerConfig(num_sims=200, stop_stable=0, stop_gap=100.0, one_step_tiebreak=True),
                            np.random.default_rng(seed))
        # every root Move is "near" the best with a gap of 100 x r_find: the one-step best wins
        assert wide.plan(agent).name == "move-1"
        pure = POUCTPlanner(PlannerConfig(num_sims=200, stop_stable=0, one_step_tiebreak=False),
                            np.random.default_rng(seed))
        a = pure.plan(agent)
        vals = {k: v for k, (n, v) in pure.action_values().items() if n}
        assert a.name == max(vals, key=vals.get)  # without the tie-break: the tree's argmax


def test_view_masses_are_the_cells_an_observation_from_there_updates():
    """``masses[n][k]`` (and the per-block ``cover``) sum the belief cell by cell over the visible
    cells inside the view's frustum: brute force with ``SearchProblem.in_view`` per cell, and the
    mass a real negative observation from that pose takes away."""
    agent = make_agent(_cfg(prior="occupancy", seed=4))
    agent.set_planner(PlannerConfig(num_sims=32))
    agent.prepare_planning()
    agent.set_look_views(range(agent.problem.num_nodes))
    p = agent.problem
    probs = [b.prob_grid(0).ravel() for b in agent.planning_beliefs()]  # what the planner plans with
    assert p.block_totals.sum(axis=0) == pytest.approx([1.0] * len(probs))
    checked = 0
    for n in range(0, p.num_nodes, 3):
        cells = np.flatnonzero(np.frombuffer(p.visibility[n], dtype=np.uint8))
        for k, view in enumerate(p.views[n]):
            inside = np.array([p.in_view(n, view, 0, int(c)) for c in cells], dtype=bool)
            for j, prob in enumerate(probs):
                want = float(prob[cells[inside]].sum())
                assert p.masses[n][k][j] == pytest.approx(want, rel=1e-9, abs=1e-12)
                if p.cover[n][k] is not None:
                    assert p.cover[n][k][1][:, j].sum() == pytest.approx(want, rel=1e-9, abs=1e-12)
            checked += 1
    assert checked >= 5
    # executing the best view of node 0 and seeing nothing takes that mass away (as the model says)
    n, k = max(((n, k) for n in range(p.num_nodes) for k in range(len(p.views[n]))),
               key=lambda nk: p.masses[nk[0]][nk[1]][0])
    m = p.masses[n][k][0]
    assert m > 0.05
    pos = agent.graph.positions_world[n]
    quat = Rotation.from_matrix(agent.region.R @ p.views[n][k].matrix()).as_quat()
    oid = agent.object_ids[0]
    before = agent.beliefs[oid].prob_grid(0).ravel().copy()
    agent.update(np.concatenate([pos, quat]), [])
    after = agent.beliefs[oid].prob_grid(0).ravel()
    seen = np.zeros(before.size, dtype=bool)
    seen[[c for c in np.flatnonzero(np.frombuffer(p.visibility[n], dtype=np.uint8))
          if p.in_view(n, p.views[n][k], 0, int(c))]] = True
    # the cells the model credits the view with lost belief relative to the rest; cells outside did not
    ratio_in = after[seen].sum() / before[seen].sum()
    ratio_out = after[~seen & (before > 0)].sum() / before[~seen & (before > 0)].sum()
    assert ratio_in < 0.5 * ratio_out
