"""The global POMDP of hierarchical search, on pomdp-py, and its two planners (POUCT, Greedy).

State: the robot's place, the bitmask of found objects, one floor column per target (flat
``i * S + j``). Actions: ``MoveTo(n)`` (a graph neighbour of the robot's place), ``STAY``
(search the local region around the place) and ``GFIND`` (declare found). Models:

- Transition: MoveTo(n) puts the robot at n; Stay keeps it; Find adds every unfound target whose
  column lies in the local region of the robot's place.
- Observation (bitmask of detected targets): after Stay, each unfound target in the place's local
  region is detected with probability ``p_stay`` (the agent's stay model: the detector's, or
  learned from the local searches run, ``hierarchical.stay_model``); MoveTo (navigation, the
  thesis' subgoal) and Find observe nothing in the model. The look the robot takes on arrival is a
  real observation all the same: it updates the 2D beliefs, and a detection makes Find legal.
- Reward (seconds, as the 3D model): MoveTo -(step_cost + cost_per_s x path length /
  linear_speed); Stay -``stay_cost`` (default step_cost + cost_per_s x stay_cost_s; the agent's
  learned stay model passes the mean cost of its local searches); Find r_find_correct per newly
  found target (r_find_wrong if none) - step_cost.
- Find is legal only right after an observation that detected an unfound target.

POUCT (``GlobalPOUCT``): pomdp-py POUCT with ``num_sims`` simulations (at most ``planning_time``
CPU seconds of the planning thread, checked every 64 simulations), a
fresh tree per plan, rollouts: Find after a detection, else Stay when the rollout's sampled target
lies in the place's region, else a uniformly drawn Move or Stay. Greedy (``GlobalGreedy``): Find
after a detection, else it picks a place and stays there when it is the robot's, else moves along
the graph's shortest path toward it. The place (``hierarchical.greedy_order``): ``rate`` = the
most expected finds per cost, ``p_stay x mass(n) / (travel cost(node -> n) + stay_cost)`` with
``mass(n)`` the unfound targets' belief in n's local region and the travel cost the model's
MoveTo costs along the cheapest path over the graph's usable edges (the order in which searching boxes minimises the expected cost to find a target in
classic search theory: largest detection probability x probability / cost first); ``mass`` = the
place with the most mass (the robot's place when it is within 10% of the best). Either order
considers only the places reachable over the usable edges (a place an aborted move marked
unreachable is no candidate: going for it kept the robot between two of its neighbours).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable

import numpy as np
import pomdp_py
from scipy.sparse.csgraph import shortest_path


class GAction(pomdp_py.Action):
    __slots__ = ("_hash", "kind", "name", "node")

    def __init__(self, kind: str, node: int = -1):
        self.kind, self.node = kind, node
        self.name = f"move-to-{node}" if kind == "move" else kind
        self._hash = hash(self.name)

    def __hash__(self):
        return self._hash

    def __eq__(self, other):
        return isinstance(other, GAction) and self.name == other.name

    def __repr__(self):
        return self.name


STAY = GAction("stay")
GFIND = GAction("find")


class GState(pomdp_py.State):
    __slots__ = ("_hash", "found", "node", "objs")

    def __init__(self, node: int, found: int, objs: tuple):
        self.node, self.found, self.objs = node, found, objs
        self._hash = hash((node, found, objs))

    def __hash__(self):
        return self._hash

    def __eq__(self, other):
        return isinstance(other, GState) and (self.node, self.found, self.objs) == (other.node, other.found, other.objs)


class GObservation(pomdp_py.Observation):
    __slots__ = ("detected",)

    def __init__(self, detected: int):
        self.detected = detected

    def __hash__(self):
        return self.detected

    def __eq__(self, other):
        return isinstance(other, GObservation) and self.detected == other.detected


class GlobalProblem:
    """The precomputed global model over one topological graph.

    ``region[n]``: bytearray over the flat columns (1 = in place n's local region); ``dist (M, M)``
    path lengths; ``moves[n]`` MoveTo actions of the neighbours of n (minus ``unreachable``);
    ``p_stay`` the detection probability of a stay.
    """

    def __init__(self, S: int, cells: np.ndarray, edges: np.ndarray, dist: np.ndarray, side_cells: int,
                 p_stay: float, reward, motion, stay_cost_s: float, num_objects: int,
                 unreachable: set = frozenset(), stay_cost: float | None = None):
        self.S, self.M = S, len(cells)
        self.num_objects = num_objects
        self.all_found = (1 << num_objects) - 1
        self.dist = dist
        self.reward, self.motion, self.stay_cost_s = reward, motion, stay_cost_s
        self.p_stay = p_stay
        self.stay_cost = float(reward.step_cost + reward.cost_per_s * stay_cost_s if stay_cost is None else stay_cost)
        ii, jj = np.mgrid[0:S, 0:S]
        self.region = []
        for i, j in cells:
            lo_i, lo_j = i - side_cells // 2, j - side_cells // 2
            reg = (ii >= lo_i) & (ii < lo_i + side_cells) & (jj >= lo_j) & (jj < lo_j + side_cells)
            self.region.append(bytearray(reg.ravel().astype(np.uint8).tobytes()))
        nbrs = [[] for _ in range(self.M)]
        for a, b in np.asarray(edges, dtype=np.int64).reshape(-1, 2):
            nbrs[a].append(int(b))
            nbrs[b].append(int(a))
        self.moves = [[GAction("move", m) for m in sorted(set(nbrs[n])) if m not in unreachable and np.isfinite(dist[n, m])]
                      for n in range(self.M)]
        self.rng = random.Random(0)
        self._obs = [GObservation(m) for m in range(1 << num_objects)]

    def move_cost(self, a: int, b: int) -> float:
        r = self.reward
        d = self.dist[a, b]
        return r.step_cost + r.cost_per_s * (d if np.isfinite(d) else 1e3) / self.motion.linear_speed

    def legal(self, node: int, detected: int, found: int) -> list:
        acts = [*self.moves[node], STAY]
        if detected & ~found:
            acts.append(GFIND)
        return acts


class GTransition(pomdp_py.TransitionModel):
    def __init__(self, p: GlobalProblem):
        self.p = p

    def sample(self, s: GState, a: GAction) -> GState:
        p = self.p
        if s.found == p.all_found:
            return s
        if a.kind == "move":
            return GState(a.node, s.found, s.objs)
        if a.kind == "find":
            reg = p.region[s.node]
            newly = 0
            for j, c in enumerate(s.objs):
                if not s.found >> j & 1 and reg[c]:
                    newly |= 1 << j
            return GState(s.node, s.found | newly, s.objs) if newly else s
        return s


class GObservationModel(pomdp_py.ObservationModel):
    def __init__(self, p: GlobalProblem):
        self.p = p

    def sample(self, s: GState, a: GAction) -> GObservation:
        p = self.p
        if s.found == p.all_found or a.kind != "stay":
            return p._obs[0]
        area, pd = p.region[s.node], p.p_stay
        rnd = p.rng.random
        m = 0
        for j, c in enumerate(s.objs):
            if not s.found >> j & 1 and area[c] and rnd() < pd:
                m |= 1 << j
        return p._obs[m]


class GReward(pomdp_py.RewardModel):
    def __init__(self, p: GlobalProblem):
        self.p = p

    def sample(self, s: GState, a: GAction, s2: GState) -> float:
        p = self.p
        if s.found == p.all_found:
            return 0.0
        r = p.reward
        if a.kind == "find":
            newly = (s2.found & ~s.found).bit_count()
            return (r.r_find_correct * newly if newly else r.r_find_wrong) - r.step_cost
        if a.kind == "stay":
            return -p.stay_cost
        return -p.move_cost(s.node, a.node)


class GPolicy(pomdp_py.RolloutPolicy):
    """Legal actions from the history (the node of the last move, the last detection); rollout per module doc."""

    def __init__(self, p: GlobalProblem, root_node: int, root_detected: int, root_found: int):
        self.p, self.root_node, self.root_detected, self.root_found = p, root_node, root_detected, root_found

    def get_all_actions(self, state=None, history=None):
        if state is not None:
            return self.p.legal(state.node, self._detected(history), state.found)
        node = self.root_node
        for a, _ in reversed(history or ()):
            if a.kind == "move":
                node = a.node
                break
        return self.p.legal(node, self._detected(history), self.root_found)

    def _detected(self, history) -> int:
        return history[-1][1].detected if history else self.root_detected

    def rollout(self, state: GState, history=None) -> GAction:
        p = self.p
        det = self._detected(history)
        if det & ~state.found:
            return GFIND
        reg = p.region[state.node]
        if any(not state.found >> j & 1 and reg[c] for j, c in enumerate(state.objs)):
            return STAY
        acts = [*p.moves[state.node], STAY]
        return acts[int(p.rng.random() * len(acts))]


class GBelief(pomdp_py.GenerativeDistribution):
    """Independent draws of each unfound target's column from its 2D belief (found: -1 -> column 0)."""

    def __init__(self, probs: list[np.ndarray | None], node: int, found: int, rng: np.random.Generator,
                 batch: int = 256):
        self.probs = [None if q is None else q.ravel() / q.sum() for q in probs]
        self.node, self.found, self.rng, self.batch = node, found, rng, batch
        self._buf: list = []

    def random(self):
        if not self._buf:
            cols = []
            for q in self.probs:
                cols.append(np.zeros(self.batch, dtype=np.int64) if q is None
                            else self.rng.choice(len(q), size=self.batch, p=q))
            self._buf = [tuple(int(x) for x in row) for row in np.stack(cols, axis=1).tolist()]
        return GState(self.node, self.found, self._buf.pop())

    def mpe(self):
        return self.random()


class GlobalPOUCT:
    """pomdp-py POUCT on :class:`GlobalProblem` (module doc); ``last_stats`` like the 3D planners."""

    name = "pouct"

    def __init__(self, hconfig, discount: float, rng: np.random.Generator):
        self.c = hconfig
        self.discount = discount
        self._np_rng = np.random.default_rng(rng.integers(2**63))
        self._rnd = random.Random(int(rng.integers(2**63)))
        self.last_stats = {"num_sims": 0, "planning_time_s": 0.0, "max_depth": 0, "stopped_early": False}
        self.tree = None

    def plan(self, problem: GlobalProblem, probs, node: int, found: int, detected: int,
             cancel: Callable[[], bool] | None = None) -> GAction:
        problem.rng = self._rnd
        policy = GPolicy(problem, node, detected, found)
        belief = GBelief(probs, node, found, self._np_rng)
        agent = pomdp_py.Agent(belief, policy, GTransition(problem), GObservationModel(problem), GReward(problem))
        t0 = time.perf_counter()
        c0 = time.thread_time()  # the cap is this thread's CPU time: a loaded machine does not cut simulations
        sims, chunk = 0, 64
        while sims < self.c.num_sims:
            n = min(chunk, self.c.num_sims - sims)
            pomdp_py.POUCT(max_depth=self.c.max_depth, planning_time=-1.0, num_sims=n, discount_factor=self.discount,
                           exploration_const=self.c.exploration_const, num_visits_init=0, value_init=0,
                           rollout_policy=policy).plan(agent)
            sims += n
            if time.thread_time() - c0 >= self.c.planning_time or (cancel is not None and cancel()):
                break
        self.tree = agent.tree
        best, best_v = None, -math.inf
        for a, q in agent.tree.children.items():
            if q.num_visits > 0 and q.value > best_v:
                best, best_v = a, q.value
        if best is None:
            best = STAY
        self.last_stats = {"num_sims": int(sims), "planning_time_s": time.perf_counter() - t0,
                           "max_depth": 0, "stopped_early": sims < self.c.num_sims}
        return best

    def action_values(self) -> dict[str, tuple[int, float]]:
        if self.tree is None:
            return {}
        return {a.name: (q.num_visits, q.value) for a, q in self.tree.children.items()}


class GlobalGreedy:
    """The Greedy global level (module doc)."""

    name = "greedy"

    def __init__(self, hconfig, discount: float, rng: np.random.Generator):
        self.order = hconfig.greedy_order
        self.last_stats = {"num_sims": 0, "planning_time_s": 0.0, "max_depth": 0, "stopped_early": False}
        self.last_scores: np.ndarray | None = None  # the places' scores of the last plan (rate or mass)

    def plan(self, problem: GlobalProblem, probs, node: int, found: int, detected: int,
             cancel: Callable[[], bool] | None = None) -> GAction:
        t0 = time.perf_counter()
        if detected & ~found:
            return GFIND
        p = np.sum([q for q in probs if q is not None], axis=0).ravel()
        mass = np.array([float(p[np.frombuffer(bytes(r), dtype=np.uint8).astype(bool)].sum()) for r in problem.region])
        # shortest paths over the graph's (usable) edges from the robot's place: in the model's
        # move cost (rate; each hop one MoveTo) or in meters (mass)
        M = problem.M
        w = np.zeros((M, M))
        for n in range(M):
            for a in problem.moves[n]:
                w[n, a.node] = max(problem.move_cost(n, a.node) if self.order == "rate" else problem.dist[n, a.node], 1e-9)
        d, pred = shortest_path(w, directed=True, return_predecessors=True, indices=node)
        if self.order == "rate":
            travel = d.copy()
            travel[node] = 0.0
            score = np.where(np.isfinite(travel),
                             problem.p_stay * mass / np.maximum(np.where(np.isfinite(travel), travel, 0.0)
                                                                + problem.stay_cost, 1e-9), 0.0)
            best = int(np.argmax(score))
            stay_here = best == node
        else:  # places the robot cannot reach over usable edges (an aborted move) are not candidates
            score = np.where(np.isfinite(d), mass, -np.inf)
            score[node] = mass[node]
            best = int(np.argmax(score))
            stay_here = mass[node] >= 0.9 * mass[best] or best == node
        self.last_scores = score
        if stay_here:
            act = STAY
        else:
            hop = best
            while pred[hop] != node and pred[hop] >= 0:
                hop = int(pred[hop])
            act = GAction("move", int(hop))
        self.last_stats = {"num_sims": 0, "planning_time_s": time.perf_counter() - t0, "max_depth": 0,
                           "stopped_early": False}
        return act


GLOBAL_PLANNERS = {"pouct": GlobalPOUCT, "greedy": GlobalGreedy}
