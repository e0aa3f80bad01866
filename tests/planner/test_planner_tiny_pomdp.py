"""POUCT (``POUCTPlanner``) on tiny search POMDPs whose optimal action and value are solved in the
test: a two-node graph, targets certainly at known cells, fixed ``num_sims`` and seeds."""

from __future__ import annotations

import functools
import random

import numpy as np
import pytest

from genmos.config import MotionConfig, PlannerConfig, RewardConfig
from genmos.octree.belief import OctreeBelief
from genmos.planner.planners import POUCTPlanner
from genmos.planner.pomdp import CameraModel, SearchProblem, View

S = 8
RES = 0.1
REWARD = RewardConfig(r_find_correct=100.0, r_find_wrong=-100.0, step_cost=1.0, cost_per_s=1.0)
MOTION = MotionConfig(linear_speed=1.0, angular_speed=0.87)
PLUS_X = View.toward(1.0, 0.0, 0.0)
NODES = [(1.5, 4.5, 4.5), (6.5, 4.5, 4.5)]  # 5 cells = 0.5 m apart; both look along +x
NEAR_NODE0 = (3, 4, 4)  # 1.5 cells ahead of node 0
NEAR_NODE1 = (7, 4, 4)  # 1 cell ahead of node 1


def _flat(c):
    return (c[0] * S + c[1]) * S + c[2]


class _Planning:
    """What a planner reads from an agent (planners module doc), here with a hand-made problem and
    certain beliefs (real OctreeBeliefs holding all mass on one cell per object)."""

    def __init__(self, problem: SearchProblem, cells, found: int = 0, detected: int = 0):
        self.problem = problem
        self._beliefs = []
        for c in cells:
            v = np.zeros((S, S, S))
            v[c] = 1.0
            self._beliefs.append(OctreeBelief(S, values=v))
        self.robot_node = 0
        self.robot_view = PLUS_X
        self.found_mask = found
        self.last_detected = detected
        self.done = False
        problem.root_node = 0
        problem.root_detected = detected & ~found
        problem.root_find_blocked = False
        problem.find_needs_detection = True

    def planning_beliefs(self, unfound_only: bool = False):
        return [b for j, b in enumerate(self._beliefs) if not (unfound_only and self.found_mask >> j & 1)]


def _problem(vis0, vis1, p_detect=0.9, num_objects=1):
    visibility = []
    for cells in (vis0, vis1):
        v = bytearray(S**3)
        for c in cells:
            v[_flat(c)] = 1
        visibility.append(v)
    cams = [CameraModel(60.0, 1.0, 0.5, 10.0, p_detect) for _ in range(num_objects)]
    return SearchProblem(S, NODES, [[1], [0]], visibility, cams, REWARD, RES, random.Random(0),
                         motion=MOTION, move_to="neighbors")


def _plan(agent, num_sims, seed=0, **kw):
    # the tree's own choice (the argmax of the estimated values), which the hand solution checks;
    # the one-step tie-break among near-equal roots is tested in test_planner_matched.py
    kw.setdefault("one_step_tiebreak", False)
    cfg = PlannerConfig(num_sims=num_sims, stop_stable=0, max_depth=10, discount=0.95, **kw)
    planner = POUCTPlanner(cfg, np.random.default_rng(seed))
    action = planner.plan(agent)
    return action, planner.action_values(), planner.last_stats


def _solve(p_detect, visible_from, gamma=0.95, horizon=11):
    """Exact finite-horizon optimum of the one-object problem with the target certainly at a cell
    seen (in the +x view) from the nodes in ``visible_from``: states (node, detected), actions Find
    (legal only after a detection), look again at the node, Move to the other node. Rewards from
    the reward config: Find = r_find_correct - step_cost (terminal after); a Move costs step_cost +
    cost_per_s x meters / linear_speed (no rotation: every view is +x). Returns {action: Q} at the
    root (node 0, nothing detected yet)."""
    r = REWARD
    move_cost = {(a, b): r.step_cost + r.cost_per_s * (abs(NODES[a][0] - NODES[b][0]) * RES) / MOTION.linear_speed
                 for a in (0, 1) for b in (0, 1)}

    @functools.cache
    def q(node, detected, action, h):
        if h == 0:
            return 0.0
        if action == "find":
            return r.r_find_correct - r.step_cost  # certain target in view: found, terminal
        to = node if action == "look" else 1 - node
        pd = p_detect if to in visible_from else 0.0
        cont = pd * v(to, True, h - 1) + (1 - pd) * v(to, False, h - 1)
        return -move_cost[(node, to)] + gamma * cont

    def v(node, detected, h):
        acts = (["find"] if detected else []) + ["look", "move"]
        return max(q(node, detected, a, h) for a in acts) if h else 0.0

    return {a: q(0, False, a, horizon) for a in ("look", "move")}


def test_find_when_the_target_is_certainly_in_view_and_detected():
    """Target certainly at a cell node 0 sees, just detected: Find, value r_find_correct - step_cost."""
    p = _problem([NEAR_NODE0], [])
    action, values, stats = _plan(_Planning(p, [NEAR_NODE0], detected=1), num_sims=400)
    assert action.is_find
    visits, value = values["find"]
    assert visits > 0
    assert value == pytest.approx(REWARD.r_find_correct - REWARD.step_cost, abs=1e-9)
    assert stats["num_sims"] == 400


def test_find_of_two_targets_in_view_collects_both_rewards():
    p = _problem([NEAR_NODE0, (4, 5, 4)], [], num_objects=2)
    action, values, _ = _plan(_Planning(p, [NEAR_NODE0, (4, 5, 4)], detected=0b11), num_sims=400)
    assert action.is_find
    assert values["find"][1] == pytest.approx(2 * REWARD.r_find_correct - REWARD.step_cost, abs=1e-9)


def test_no_find_at_the_root_without_a_detection():
    p = _problem([NEAR_NODE0], [])
    action, values, _ = _plan(_Planning(p, [NEAR_NODE0], detected=0), num_sims=300)
    assert "find" not in values
    assert not action.is_find


def _assert_value(estimate, optimum, exploration_const):
    """POUCT backs up means over everything UCB1 tried below an action, so its value sits below the
    optimum by an exploration bias that shrinks with the constant (measured over seeds: ~3% at
    the default 100 with p_detect 0.9, ~6% with 0.6; < 1% at 20)."""
    assert estimate <= optimum + 0.5
    assert estimate >= optimum * (1.0 - (0.08 if exploration_const >= 100 else 0.015))


@pytest.mark.parametrize(("exploration_const", "seed"), [(100.0, 0), (20.0, 1)])
def test_move_to_the_only_node_that_sees_the_target(exploration_const, seed):
    """Target certainly at a cell only node 1 sees: Move to node 1 first, its value the solved
    optimum (``_assert_value``), above looking again at node 0 (solved lower by > 3)."""
    p_detect = 0.9
    p = _problem([], [NEAR_NODE1], p_detect=p_detect)
    action, values, _ = _plan(_Planning(p, [NEAR_NODE1]), num_sims=2500, seed=seed,
                              exploration_const=exploration_const)
    opt = _solve(p_detect, visible_from={1})
    assert opt["move"] > opt["look"] + 3.0
    assert not action.is_find and action.node == 1
    _assert_value(values["move-1"][1], opt["move"], exploration_const)
    assert values["move-1"][0] > values["move-0"][0]  # the optimum gets most visits
    assert values["move-0"][1] < values["move-1"][1]


def test_look_again_when_only_the_current_node_sees_the_target():
    """Target certainly seen only from node 0 (the robot's), nothing detected yet: looking again
    (Move to its own node, step_cost only) beats going away; its value the solved optimum."""
    p_detect = 0.6
    p = _problem([NEAR_NODE0], [], p_detect=p_detect)
    action, values, _ = _plan(_Planning(p, [NEAR_NODE0]), num_sims=2500, seed=3, exploration_const=20.0)
    opt = _solve(p_detect, visible_from={0})
    assert opt["look"] > opt["move"] + 3.0
    assert not action.is_find and action.node == 0 and action.look == 0
    _assert_value(values["move-0"][1], opt["look"], 20.0)


def test_no_find_at_the_root_right_after_a_failed_find():
    """Detected, but the last real action was a Find that found nothing: the root offers no Find
    (the model cannot tell why it failed), so POUCT looks again or moves."""
    p = _problem([NEAR_NODE0], [])
    agent = _Planning(p, [NEAR_NODE0], detected=1)
    p.root_find_blocked = True
    action, values, _ = _plan(agent, num_sims=300)
    assert "find" not in values and not action.is_find
    p.root_find_blocked = False
    action, values, _ = _plan(agent, num_sims=300)
    assert action.is_find
