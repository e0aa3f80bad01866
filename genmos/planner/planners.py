"""Planners behind one interface, selected by name: ``pouct``, ``greedy``, ``random``.

A planner reads an agent (``SearchAgent`` or anything with the same planning
attributes: ``problem``, ``planning_beliefs()``, ``robot_node``, ``robot_view``,
``found_mask``, ``last_detected``, ``done``) and never changes its beliefs:

- ``plan(agent, cancel=None) -> MosAction``; afterwards ``last_stats`` is
  ``{"num_sims", "planning_time_s", "max_depth"}``. Raises SearchFinishedError
  when every target is found.
- ``update(agent, action, observation)``: the executed action and the
  ``MosObservation`` received (POUCT prunes its tree to that branch).
- ``reset()``: forget any search tree (new graph, or the belief changed a lot).

One planner per agent; planners are not thread-safe.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable

import numpy as np
import pomdp_py

from genmos.config import PlannerConfig
from genmos.errors import InvalidConfigError, SearchFinishedError
from genmos.planner.pomdp import (
    FIND,
    BeliefSampler,
    MosAction,
    MosObservation,
    MosObservationModel,
    MosPolicyModel,
    MosRewardModel,
    MosTransitionModel,
    SearchProblem,
)

_CHUNK_S = 0.05  # POUCT runs in chunks of at most this long so the cancel callback is polled
_CHUNK_SIMS = 256


def _check_not_done(agent) -> None:
    if agent.done:
        raise SearchFinishedError("every target is already found: nothing left to plan")


def tree_depth(root) -> int:
    """Depth (in actions) of the deepest VNode below ``root`` (iterative DFS)."""
    best = 0
    stack = [(root, 0)]
    while stack:
        v, d = stack.pop()
        best = max(best, d)
        for q in v.children.values():
            for c in q.children.values():
                if c is not None:
                    stack.append((c, d + 1))
    return best


class POUCTPlanner:
    """pomdp-py POUCT over Move(node) / Find with the 3D-MOS models of ``genmos.planner.pomdp``.

    Budget: ``num_sims`` > 0 simulations, else ``planning_time`` seconds
    (checked between simulations); ``cancel()`` is polled every 50 ms / 256
    simulations. The tree is kept between steps (pruned to the executed
    action and received observation) while the agent's SearchProblem (view
    graph) stays the same.
    """

    name = "pouct"

    def __init__(self, config: PlannerConfig, rng: np.random.Generator):
        self.config = config
        self._np_rng = np.random.default_rng(rng.integers(2**63))
        self._rnd = random.Random(int(rng.integers(2**63)))
        self._problem: SearchProblem | None = None
        self._pomdp_agent: pomdp_py.Agent | None = None
        self._policy: MosPolicyModel | None = None
        self.last_stats = {"num_sims": 0, "planning_time_s": 0.0, "max_depth": 0}

    def reset(self) -> None:
        self._pomdp_agent = None

    def _ensure(self, agent) -> pomdp_py.Agent:
        problem = agent.problem
        if problem is not self._problem or self._pomdp_agent is None:
            self._problem = problem
            self._policy = MosPolicyModel(problem, self.config.rollout_policy)
            belief = self._belief(agent)
            self._pomdp_agent = pomdp_py.Agent(
                belief,
                self._policy,
                MosTransitionModel(problem),
                MosObservationModel(problem),
                MosRewardModel(problem),
            )
        else:
            self._pomdp_agent.set_belief(self._belief(agent))
        problem.rng = self._rnd
        return self._pomdp_agent

    def _belief(self, agent) -> BeliefSampler:
        return BeliefSampler(
            agent.problem, agent.planning_beliefs(), agent.robot_node, agent.robot_view, agent.found_mask,
            self._np_rng,
        )

    def _pouct(self, num_sims: int, planning_time: float) -> pomdp_py.POUCT:
        c = self.config
        return pomdp_py.POUCT(
            max_depth=c.max_depth,
            planning_time=planning_time,
            num_sims=num_sims,
            discount_factor=c.discount,
            exploration_const=c.exploration_const,
            num_visits_init=0,
            value_init=0,
            rollout_policy=self._policy,
        )

    def plan(self, agent, cancel: Callable[[], bool] | None = None) -> MosAction:
        _check_not_done(agent)
        pa = self._ensure(agent)
        c = self.config
        start = time.perf_counter()
        total = 0
        while True:
            if c.num_sims > 0:
                n = min(_CHUNK_SIMS, c.num_sims - total)
                self._pouct(n, -1.0).plan(pa)
                total += n
                done = total >= c.num_sims
            else:
                left = c.planning_time - (time.perf_counter() - start)
                pl = self._pouct(-1, max(1e-4, min(_CHUNK_S, left)))
                pl.plan(pa)
                total += pl.last_num_sims
                done = time.perf_counter() - start >= c.planning_time
            if done or (cancel is not None and cancel()):
                break
        elapsed = time.perf_counter() - start
        root = pa.tree
        best, best_v = None, -math.inf
        for a, q in root.children.items():
            if q.num_visits > 0 and q.value > best_v:
                best, best_v = a, q.value
        if best is None:
            best = next(iter(root.children))
        self.last_stats = {"num_sims": int(total), "planning_time_s": float(elapsed), "max_depth": tree_depth(root)}
        return best

    def action_values(self) -> dict[str, tuple[int, float]]:
        """{action name: (visits, value)} at the root of the current tree (diagnostics)."""
        if self._pomdp_agent is None or getattr(self._pomdp_agent, "tree", None) is None:
            return {}
        return {a.name: (q.num_visits, q.value) for a, q in self._pomdp_agent.tree.children.items()}

    def update(self, agent, action: MosAction, observation: MosObservation) -> None:
        pa = self._pomdp_agent
        if pa is None or agent.problem is not self._problem:
            self.reset()
            return
        tree = getattr(pa, "tree", None)
        if tree is None or tree[action] is None or observation not in tree[action]:
            self.reset()
            return
        pa.update_history(action, observation)
        self._pouct(1, -1.0).update(pa, action, observation)


class _BaselinePlanner:
    """Shared part of the baselines: Find when an unfound target was detected in the last
    observation (and the last action was not an unsuccessful Find); else ``_move(agent)``."""

    name = ""

    def __init__(self, config: PlannerConfig, rng: np.random.Generator):
        self.config = config
        self._rnd = random.Random(int(rng.integers(2**63)))
        self._last_find_failed = False
        self.last_stats = {"num_sims": 0, "planning_time_s": 0.0, "max_depth": 0}

    def reset(self) -> None:
        self._last_find_failed = False

    def plan(self, agent, cancel: Callable[[], bool] | None = None) -> MosAction:
        _check_not_done(agent)
        start = time.perf_counter()
        if agent.last_detected & ~agent.found_mask and not self._last_find_failed:
            action = FIND
        else:
            action = self._move(agent)
        self.last_stats = {"num_sims": 0, "planning_time_s": time.perf_counter() - start, "max_depth": 1}
        return action

    def _move(self, agent) -> MosAction:
        raise NotImplementedError

    def update(self, agent, action: MosAction, observation: MosObservation) -> None:
        self._last_find_failed = bool(action is not None and action.is_find and agent.last_find_newly == 0)


class GreedyPlanner(_BaselinePlanner):
    """Find on detection (see ``_BaselinePlanner``); else move straight to the graph node nearest
    the highest-belief cell of the unfound targets (preferring nodes that see that cell); if the
    robot is already there, to the nearest other node that sees it, else the nearest other node.
    (The thesis' Greedy: "the view position graph node closest to the highest belief location".)"""

    name = "greedy"

    def _move(self, agent) -> MosAction:
        p: SearchProblem = agent.problem
        node = agent.robot_node
        cell = _best_cell(agent)
        if cell < 0 or p.num_nodes == 1:
            return p.moves[node]
        c = p.cell_center(cell)
        d = [math.dist(c, q) for q in p.node_pos]
        nodes = [n for n in range(p.num_nodes) if n == node or n not in p.unreachable]
        seeing = [n for n in nodes if p.visibility[n][cell]]
        goal = min(seeing or nodes, key=lambda n: (d[n], n))
        if goal == node:
            others = [n for n in nodes if n != node]
            if not others:
                return p.moves[node]
            goal = min([n for n in others if p.visibility[n][cell]] or others, key=lambda n: (d[n], n))
        return p.moves[goal]


class RandomPlanner(_BaselinePlanner):
    """Find on detection (see ``_BaselinePlanner``); else move to a graph node drawn uniformly
    from the reachable nodes other than the robot's (the thesis' Random)."""

    name = "random"

    def _move(self, agent) -> MosAction:
        p: SearchProblem = agent.problem
        others = [n for n in range(p.num_nodes) if n != agent.robot_node and n not in p.unreachable]
        if not others:
            return p.moves[agent.robot_node]
        return p.moves[others[int(self._rnd.random() * len(others))]]


def _best_cell(agent) -> int:
    """Flat ground cell of highest probability over the unfound targets' beliefs (-1 if none)."""
    best, best_p = -1, -1.0
    for b in agent.planning_beliefs(unfound_only=True):
        keys, probs = b.top_k(1, level=0)
        if len(probs) and probs[0] > best_p:
            best_p = float(probs[0])
            best = int(agent.problem.flat(keys)[0])
    return best


PLANNERS = {"pouct": POUCTPlanner, "greedy": GreedyPlanner, "random": RandomPlanner}


def make_planner(config: PlannerConfig, rng: np.random.Generator):
    """The planner named by ``config.type`` (InvalidConfigError for an unknown name)."""
    cls = PLANNERS.get(config.type)
    if cls is None:
        raise InvalidConfigError(f"unknown planner type {config.type!r}; known: {sorted(PLANNERS)}")
    return cls(config, rng)
