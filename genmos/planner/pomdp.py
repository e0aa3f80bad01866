"""The 3D-MOS POMDP on pomdp-py: states, actions, observations and models.

Everything here runs millions of times per search, so it uses plain Python
scalars: grid cells are flat integer indices ``(i << 2b) | (j << b) | k`` of
the ground grid (``b = log2(octree_size)``), a camera view is nine floats,
and the visibility from a graph node is a cached ``bytearray`` over the flat
cells (1 = the cell centre is within range of the node and not occluded,
computed once per graph with the octree camera's ray casting). No numpy on
tiny vectors, no scipy.

Factored state (OO-POMDP, objects static): the robot (graph node, camera
view, bitmask of found objects) and one ground cell per target.

- ``Move(n)``: go to graph node ``n`` and look toward an unfound target: the
  first unfound target (in object order) whose cell is visible from ``n``,
  else the first unfound target.
- ``Find``: declares found every unfound target whose cell is inside the
  current frustum and visible (optionally within ``find_facing_tol_deg`` of
  the view axis).
- Terminal: all targets found; terminal states are absorbing with reward 0
  and the null observation (pomdp-py's rollouts ignore terminals).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

import numpy as np
import pomdp_py

from genmos.config import RewardConfig


def popcount(x: int) -> int:
    return x.bit_count()


class View:
    """A camera view in grid coordinates: forward f, left l, up u (unit, orthonormal)."""

    __slots__ = ("fx", "fy", "fz", "lx", "ly", "lz", "ux", "uy", "uz")

    def __init__(self, f: Sequence[float], l: Sequence[float], u: Sequence[float]):
        self.fx, self.fy, self.fz = float(f[0]), float(f[1]), float(f[2])
        self.lx, self.ly, self.lz = float(l[0]), float(l[1]), float(l[2])
        self.ux, self.uy, self.uz = float(u[0]), float(u[1]), float(u[2])

    @staticmethod
    def toward(dx: float, dy: float, dz: float) -> View:
        """The view looking along (dx, dy, dz) with no roll (camera z as close to world z as possible)."""
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        if n < 1e-9:
            return View((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        fx, fy, fz = dx / n, dy / n, dz / n
        h = math.sqrt(fx * fx + fy * fy)
        if h < 1e-9:  # straight up or down: left = grid +y
            lx, ly, lz = 0.0, 1.0, 0.0
        else:  # left = z_world x f, normalized
            lx, ly, lz = -fy / h, fx / h, 0.0
        # up = f x left
        ux = fy * lz - fz * ly
        uy = fz * lx - fx * lz
        uz = fx * ly - fy * lx
        return View((fx, fy, fz), (lx, ly, lz), (ux, uy, uz))

    def angle_to(self, other: View) -> float:
        """Angle between the two view axes, radians."""
        c = self.fx * other.fx + self.fy * other.fy + self.fz * other.fz
        return math.acos(max(-1.0, min(1.0, c)))

    def matrix(self) -> np.ndarray:
        """3x3 rotation whose columns are (f, l, u): camera frame -> grid frame."""
        return np.array(
            [[self.fx, self.lx, self.ux], [self.fy, self.ly, self.uy], [self.fz, self.lz, self.uz]], dtype=float
        )


class CameraModel:
    """Frustum and detection probability of one object's detector, in grid cells."""

    __slots__ = ("far", "near", "p_detect", "tan_h", "tan_v")

    def __init__(self, fov_deg: float, aspect: float, near_cells: float, far_cells: float, p_detect: float):
        self.tan_h = math.tan(math.radians(fov_deg) / 2.0)
        self.tan_v = self.tan_h / aspect
        self.near = float(near_cells)
        self.far = float(far_cells)
        self.p_detect = float(p_detect)


def detection_probability(alpha: float, beta: float, true_positive: float | None = None) -> float:
    """P(detect | object visible) for planning: the detector's true_positive if given, else alpha/(alpha+beta).

    Clipped to [0.01, 0.999] so that simulated searches never rely on a perfect detector.
    """
    p = true_positive if true_positive is not None else alpha / max(alpha + beta, 1e-12)
    return min(0.999, max(0.01, float(p)))


class MosState(pomdp_py.State):
    """Joint state: robot ``node``, camera ``view``, ``found`` bitmask, ``objs`` flat cell per object."""

    __slots__ = ("_hash", "found", "node", "objs", "view")

    def __init__(self, node: int, view: View, found: int, objs: tuple):
        self.node = node
        self.view = view
        self.found = found
        self.objs = objs
        self._hash = hash((node, found, objs))

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, MosState)
            and self.node == other.node
            and self.found == other.found
            and self.objs == other.objs
            and self.view is other.view
        )

    def __repr__(self) -> str:
        return f"MosState(node={self.node}, found={self.found:b}, objs={self.objs})"


class MosAction(pomdp_py.Action):
    """Base of Move and Find; actions are interned and compared by identity-equivalent keys."""

    __slots__ = ("_hash", "name")

    def __init__(self, name: str):
        self.name = name
        self._hash = hash(name)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return isinstance(other, MosAction) and self.name == other.name

    def __repr__(self) -> str:
        return self.name

    __str__ = __repr__


class Move(MosAction):
    """Move to view-graph node ``node`` and look toward an unfound target."""

    __slots__ = ("node",)
    is_find = False

    def __init__(self, node: int):
        super().__init__(f"move-{node}")
        self.node = node


class Find(MosAction):
    """Declare found every unfound target inside the current view."""

    __slots__ = ()
    is_find = True

    def __init__(self):
        super().__init__("find")


FIND = Find()


class MosObservation(pomdp_py.Observation):
    """Bitmask of the objects detected in the current view (0 = nothing)."""

    __slots__ = ("detected",)

    def __init__(self, detected: int):
        self.detected = detected

    def __hash__(self) -> int:
        return self.detected

    def __eq__(self, other) -> bool:
        return isinstance(other, MosObservation) and self.detected == other.detected

    def __repr__(self) -> str:
        return f"MosObservation({self.detected:b})"


class SearchProblem:
    """Everything the planning models need, precomputed once per view graph.

    ``node_pos``: node positions in grid coordinates; ``neighbors[n]``: graph
    neighbours of node n; ``visibility[n]``: bytearray over flat ground cells;
    ``cameras[j]``: CameraModel of object j; distances in meters;
    ``unreachable``: nodes no Move leads to (aborted moves; the planners skip them).
    """

    def __init__(
        self,
        octree_size: int,
        node_pos: Sequence[Sequence[float]],
        neighbors: Sequence[Sequence[int]],
        visibility: Sequence[bytearray],
        cameras: Sequence[CameraModel],
        reward: RewardConfig,
        res: float,
        rng: random.Random,
        find_facing_tol_deg: float | None = None,
        unreachable: Sequence[int] = (),
    ):
        if octree_size & (octree_size - 1) or octree_size < 2:
            raise ValueError(f"octree_size must be a power of two, got {octree_size}")
        self.size = octree_size
        self.bits = octree_size.bit_length() - 1
        self.mask = octree_size - 1
        self.node_pos = [tuple(float(c) for c in p) for p in node_pos]
        self.num_nodes = len(self.node_pos)
        self.visibility = list(visibility)
        self.cameras = list(cameras)
        self.num_objects = len(self.cameras)
        self.all_found = (1 << self.num_objects) - 1
        self.reward = reward
        self.res = float(res)
        self.rng = rng
        self.cos_tol = None if find_facing_tol_deg is None else math.cos(math.radians(find_facing_tol_deg))
        self.dist_m = [
            [math.dist(a, b) * self.res for b in self.node_pos] for a in self.node_pos
        ]
        self.moves = [Move(n) for n in range(self.num_nodes)]
        self.unreachable = frozenset(int(n) for n in unreachable)  # nodes a move to is not offered
        # legal actions per node: Find, look again from here, move to each reachable neighbour
        self.actions = [
            [FIND, self.moves[n]]
            + [self.moves[m] for m in sorted(set(neighbors[n])) if m != n and m not in self.unreachable]
            for n in range(self.num_nodes)
        ]
        self.all_actions = [FIND] + self.moves
        self._obs = {}
        self._views = {}

    # --- geometry -----------------------------------------------------------------
    def cell_center(self, cell: int) -> tuple[float, float, float]:
        b, m = self.bits, self.mask
        return ((cell >> (2 * b)) + 0.5, ((cell >> b) & m) + 0.5, (cell & m) + 0.5)

    def flat(self, keys: np.ndarray) -> np.ndarray:
        """Flat cell indices of ground keys (N,3)."""
        keys = np.asarray(keys, dtype=np.int64)
        return (keys[:, 0] << (2 * self.bits)) | (keys[:, 1] << self.bits) | keys[:, 2]

    def view_at(self, node: int, cell: int) -> View:
        """The (cached) view from ``node`` toward the centre of ``cell``."""
        key = (node, cell)
        v = self._views.get(key)
        if v is None:
            p = self.node_pos[node]
            c = self.cell_center(cell)
            v = View.toward(c[0] - p[0], c[1] - p[1], c[2] - p[2])
            if len(self._views) > 500_000:
                self._views.clear()
            self._views[key] = v
        return v

    def in_view(self, node: int, view: View, obj: int, cell: int) -> bool:
        """True iff ``cell`` is visible from ``node`` and inside object ``obj``'s frustum for ``view``."""
        if not self.visibility[node][cell]:
            return False
        b, m = self.bits, self.mask
        p = self.node_pos[node]
        dx = (cell >> (2 * b)) + 0.5 - p[0]
        dy = ((cell >> b) & m) + 0.5 - p[1]
        dz = (cell & m) + 0.5 - p[2]
        cam = self.cameras[obj]
        x = dx * view.fx + dy * view.fy + dz * view.fz
        if x < cam.near or x > cam.far:
            return False
        y = dx * view.lx + dy * view.ly + dz * view.lz
        if y > x * cam.tan_h or -y > x * cam.tan_h:
            return False
        z = dx * view.ux + dy * view.uy + dz * view.uz
        return -x * cam.tan_v <= z <= x * cam.tan_v

    def facing(self, node: int, view: View, cell: int) -> bool:
        """True when no facing tolerance is set, or the cell is within it of the view axis."""
        if self.cos_tol is None:
            return True
        p = self.node_pos[node]
        c = self.cell_center(cell)
        dx, dy, dz = c[0] - p[0], c[1] - p[1], c[2] - p[2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d < 1e-9:
            return True
        return (dx * view.fx + dy * view.fy + dz * view.fz) / d >= self.cos_tol

    def look_cell(self, node: int, found: int, objs: tuple) -> int:
        """Cell that Move(node) looks at: first unfound object visible from node, else first unfound; -1 if none."""
        vis = self.visibility[node]
        first = -1
        for j in range(self.num_objects):
            if found >> j & 1:
                continue
            c = objs[j]
            if vis[c]:
                return c
            if first < 0:
                first = c
        return first

    def observation(self, detected: int) -> MosObservation:
        o = self._obs.get(detected)
        if o is None:
            o = self._obs[detected] = MosObservation(detected)
        return o

    def detected_in(self, state: MosState) -> int:
        """Bitmask of unfound objects of ``state`` that are in view (frustum + visibility)."""
        m = 0
        for j in range(self.num_objects):
            if not (state.found >> j & 1) and self.in_view(state.node, state.view, j, state.objs[j]):
                m |= 1 << j
        return m


class MosTransitionModel(pomdp_py.TransitionModel):
    """Deterministic T(s' | s, a).

    Move(n): robot at n, view toward ``look_cell``; Find: adds every unfound
    object in view (and facing, if a tolerance is set); terminal s: s' = s.
    """

    def __init__(self, problem: SearchProblem):
        self.p = problem

    def sample(self, state: MosState, action: MosAction) -> MosState:
        p = self.p
        if state.found == p.all_found:
            return state
        if action.is_find:
            newly = 0
            for j in range(p.num_objects):
                if state.found >> j & 1:
                    continue
                c = state.objs[j]
                if p.in_view(state.node, state.view, j, c) and p.facing(state.node, state.view, c):
                    newly |= 1 << j
            if not newly:
                return state
            return MosState(state.node, state.view, state.found | newly, state.objs)
        n = action.node
        cell = p.look_cell(n, state.found, state.objs)
        view = state.view if cell < 0 else p.view_at(n, cell)
        return MosState(n, view, state.found, state.objs)

    def probability(self, next_state, state, action) -> float:
        return 1.0 if next_state == self.sample(state, action) else 0.0


class MosObservationModel(pomdp_py.ObservationModel):
    """O(o | s', a): each unfound object whose cell is in view in s' is detected
    independently with probability ``p_detect`` (from alpha/beta or the true
    positive rate); objects out of view are never detected; terminal s' gives 0."""

    def __init__(self, problem: SearchProblem):
        self.p = problem

    def sample(self, next_state: MosState, action: MosAction) -> MosObservation:
        p = self.p
        if next_state.found == p.all_found:
            return p.observation(0)
        rnd = p.rng.random
        m = 0
        for j in range(p.num_objects):
            if next_state.found >> j & 1:
                continue
            if p.in_view(next_state.node, next_state.view, j, next_state.objs[j]) and rnd() < p.cameras[j].p_detect:
                m |= 1 << j
        return p.observation(m)

    def probability(self, observation: MosObservation, next_state: MosState, action) -> float:
        p = self.p
        if next_state.found == p.all_found:
            return 1.0 if observation.detected == 0 else 0.0
        prob = 1.0
        for j in range(p.num_objects):
            bit = observation.detected >> j & 1
            if next_state.found >> j & 1:
                if bit:
                    return 0.0
                continue
            pd = p.cameras[j].p_detect if p.in_view(next_state.node, next_state.view, j, next_state.objs[j]) else 0.0
            prob *= pd if bit else 1.0 - pd
        return prob


class MosRewardModel(pomdp_py.RewardModel):
    """R(s, a, s'): Find: r_find_correct per newly found object, r_find_wrong if none;
    Move: -(cost_per_m x meters + cost_per_rad x radians turned); every action also
    pays step_cost; 0 from a terminal s."""

    def __init__(self, problem: SearchProblem):
        self.p = problem

    def sample(self, state: MosState, action: MosAction, next_state: MosState) -> float:
        p = self.p
        if state.found == p.all_found:
            return 0.0
        r = p.reward
        if action.is_find:
            newly = popcount(next_state.found & ~state.found)
            return (r.r_find_correct * newly if newly else r.r_find_wrong) - r.step_cost
        return -(
            r.step_cost
            + r.cost_per_m * p.dist_m[state.node][action.node]
            + r.cost_per_rad * state.view.angle_to(next_state.view)
        )


class MosPolicyModel(pomdp_py.RolloutPolicy):
    """Legal actions: Find, Move(current node) and Move(neighbour); rollout per ``kind``.

    ``heuristic``: Find when an unfound target of the state is in view; else
    Move to a legal node that sees an unfound target (random among them),
    else a random legal Move. ``random``: uniform over legal actions.
    """

    def __init__(self, problem: SearchProblem, kind: str = "heuristic"):
        if kind not in ("heuristic", "random"):
            raise ValueError(f"unknown rollout policy {kind!r}")
        self.p = problem
        self.kind = kind

    def get_all_actions(self, state=None, history=None):
        if state is None:
            return self.p.all_actions
        return self.p.actions[state.node]

    def rollout(self, state: MosState, history=None) -> MosAction:
        p = self.p
        acts = p.actions[state.node]
        rnd = p.rng.random
        if self.kind == "random" or state.found == p.all_found:
            return acts[int(rnd() * len(acts))]
        if p.detected_in(state):
            return FIND
        good = []
        for a in acts[1:]:
            vis = p.visibility[a.node]
            for j in range(p.num_objects):
                if not (state.found >> j & 1) and vis[state.objs[j]]:
                    good.append(a)
                    break
        if good:
            return good[int(rnd() * len(good))]
        return acts[1 + int(rnd() * (len(acts) - 1))]


class BeliefSampler(pomdp_py.GenerativeDistribution):
    """Joint-state belief for the planner: the robot state is known, object cells are
    independent draws from each unfound object's octree belief (found objects get -1).

    ``random()`` hands out states from batches drawn with ``OctreeBelief.sample``
    (vectorized, ``batch`` states at a time), converted to Python tuples once per batch.
    """

    def __init__(self, problem: SearchProblem, beliefs: Sequence, node: int, view: View, found: int,
                 rng: np.random.Generator, batch: int = 4096):
        self.p = problem
        self.beliefs = list(beliefs)
        self.node = node
        self.view = view
        self.found = found
        self.np_rng = rng
        self.batch = int(batch)
        self._buf: list = []

    def _refill(self) -> None:
        n = self.batch
        cols = []
        for j, b in enumerate(self.beliefs):
            if self.found >> j & 1:
                cols.append([-1] * n)
            else:
                keys = b.sample(n, level=0, rng=self.np_rng)
                cols.append(self.p.flat(keys).tolist())
        self._buf = list(zip(*cols))
        self._buf.reverse()

    def random(self) -> MosState:
        if not self._buf:
            self._refill()
        return MosState(self.node, self.view, self.found, self._buf.pop())

    def mpe(self):
        raise NotImplementedError("BeliefSampler is a sampler; query the octree beliefs for the MPE")
