"""The 3D-MOS POMDP on pomdp-py: states, actions, observations and models.

Everything here runs millions of times per search, so it uses plain Python
scalars: grid cells are flat integer indices ``(i << 2b) | (j << b) | k`` of
the ground grid (``b = log2(octree_size)``), a camera view is nine floats,
and the visibility from a graph node is a cached ``bytearray`` over the flat
cells (1 = the cell centre is within the camera's range of the node and not
occluded, computed once per graph with the octree camera's ray casting).

Factored state (OO-POMDP, objects static): the robot (graph node, look index,
camera view, bitmask of found objects) and one ground cell per target.

- ``Move(n, k)``: go to graph node ``n`` and look along ``views[n][k]``, the
  k-th of the node's look directions that the agent chose from the belief
  before planning (the thesis' Move followed by Look(theta), theta an action
  parameter). The direction never depends on the hidden target cells, so the
  executed Move turns the camera exactly as the model assumed.
- ``Find``: declares found every unfound target whose cell is inside the
  current frustum and visible (optionally within ``find_facing_tol_deg`` of
  the view axis).
- Rewards in time units: a Move costs ``step_cost + cost_per_s x (meters /
  linear_speed + radians / angular_speed)``, the same seconds the robot spends
  (meters along the agent's collision-free path, ``genmos.planner.paths``).
- Terminal: all targets found; terminal states are absorbing with reward 0
  and the null observation (pomdp-py's rollouts ignore terminals).
"""

from __future__ import annotations

import bisect
import math
import random
from collections.abc import Sequence

import numpy as np
import pomdp_py

from genmos.config import MotionConfig, RewardConfig

_NO_PATH_M = 1.0e3  # the length a Move with no path is priced at (its node is also unreachable)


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
    def toward(dx: float, dy: float, dz: float, up: Sequence[float] = (0.0, 0.0, 1.0)) -> View:
        """The view looking along (dx, dy, dz) with no roll: left = up x forward (normalized), so
        the camera's up axis is as close to ``up`` (unit, in the same frame) as possible. Looking
        along ``up`` or against it, left is grid +y made orthogonal to forward (grid +x if parallel)."""
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        if n < 1e-9:
            return View((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        fx, fy, fz = dx / n, dy / n, dz / n
        ax, ay, az = float(up[0]), float(up[1]), float(up[2])
        lx, ly, lz = ay * fz - az * fy, az * fx - ax * fz, ax * fy - ay * fx  # up x f
        h = math.sqrt(lx * lx + ly * ly + lz * lz)
        if h < 1e-9:  # along up: grid +y (else +x) minus its component along f
            lx, ly, lz = (0.0, 1.0, 0.0) if abs(fy) < 0.9 else (1.0, 0.0, 0.0)
            d = lx * fx + ly * fy + lz * fz
            lx, ly, lz = lx - d * fx, ly - d * fy, lz - d * fz
            h = math.sqrt(lx * lx + ly * ly + lz * lz)
        lx, ly, lz = lx / h, ly / h, lz / h
        # up = f x left
        ux = fy * lz - fz * ly
        uy = fz * lx - fx * lz
        uz = fx * ly - fy * lx
        return View((fx, fy, fz), (lx, ly, lz), (ux, uy, uz))

    def angle_to(self, other: View) -> float:
        """Angle between the two view axes, radians."""
        c = self.fx * other.fx + self.fy * other.fy + self.fz * other.fz
        return math.acos(max(-1.0, min(1.0, c)))

    def rotation_to(self, other: View) -> float:
        """Rotation angle (radians) taking this camera orientation to ``other``: the geodesic on
        SO(3), ``acos((trace(R1^T R2) - 1) / 2)``, what a robot turning its camera pays."""
        t = (self.fx * other.fx + self.fy * other.fy + self.fz * other.fz
             + self.lx * other.lx + self.ly * other.ly + self.lz * other.lz
             + self.ux * other.ux + self.uy * other.uy + self.uz * other.uz)
        return math.acos(max(-1.0, min(1.0, 0.5 * (t - 1.0))))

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


def frustum_mask(rel: np.ndarray, view: View, cam: CameraModel) -> np.ndarray:
    """bool (N,): which offsets ``rel`` (N, 3) from the camera (grid cells) lie in ``cam``'s frustum
    along ``view`` (the vectorized form of :meth:`SearchProblem.in_view`, without occlusion)."""
    R = view.matrix()
    local = rel @ R  # columns: x along f, y along l, z along u
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    return (x >= cam.near) & (x <= cam.far) & (np.abs(y) <= x * cam.tan_h) & (np.abs(z) <= x * cam.tan_v)


def detection_probability(alpha: float, beta: float, true_positive: float | None = None) -> float:
    """P(detect | object visible) for planning: the detector's true_positive if given, else alpha/(alpha+beta).

    Clipped to [0.01, 0.999] so that simulated searches never rely on a perfect detector.
    """
    p = true_positive if true_positive is not None else alpha / max(alpha + beta, 1e-12)
    return min(0.999, max(0.01, float(p)))


class MosState(pomdp_py.State):
    """Joint state: robot ``node``, ``look`` index (-1 = the robot's current, unplanned view),
    camera ``view``, ``found`` bitmask, ``objs`` flat cell per object."""

    __slots__ = ("_hash", "found", "look", "node", "objs", "view")

    def __init__(self, node: int, view: View, found: int, objs: tuple, look: int = -1):
        self.node = node
        self.look = look
        self.view = view
        self.found = found
        self.objs = objs
        self._hash = hash((node, look, found, objs))

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, MosState)
            and self.node == other.node
            and self.look == other.look
            and self.found == other.found
            and self.objs == other.objs
            and self.view is other.view
        )

    def __repr__(self) -> str:
        return f"MosState(node={self.node}, look={self.look}, found={self.found:b}, objs={self.objs})"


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
    """Move to view-graph node ``node`` and look along its ``look``-th direction (``move-N`` for
    look 0, ``move-N-lookK`` otherwise)."""

    __slots__ = ("look", "node")
    is_find = False

    def __init__(self, node: int, look: int = 0):
        super().__init__(f"move-{node}" if look == 0 else f"move-{node}-look{look}")
        self.node = node
        self.look = look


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
    ``cameras[j]``: CameraModel of object j; ``dist_m[a][b]``: travel length from node a to b
    in meters (default: straight lines; the agent passes path lengths); ``motion``:
    the robot's speeds. ``move_to`` "all": Move to any node, "neighbors": to a
    graph neighbour (plus the looks at the current node either way).

    Look directions: ``set_views(views, masses)`` before planning, ``views[n]``
    a list of Views at node n, ``masses[n][k][j]`` the belief mass of object j
    that view (n, k) sees (the heuristic rollout's weights). Without it each
    node has one view along grid +x.
    ``unreachable``: nodes no Move leads to (aborted moves; the planners skip them).
    ``up``: the world's up direction in grid coordinates (a rotated region's ``R.T @ z``); the
    views this problem makes keep it (no roll in the world).
    """

    level = 0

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
        motion: MotionConfig | None = None,
        move_to: str = "all",
        unreachable: Sequence[int] = (),
        dist_m=None,
        up: Sequence[float] = (0.0, 0.0, 1.0),
    ):
        if octree_size & (octree_size - 1) or octree_size < 2:
            raise ValueError(f"octree_size must be a power of two, got {octree_size}")
        if move_to not in ("all", "neighbors"):
            raise ValueError(f"move_to must be 'all' or 'neighbors', got {move_to!r}")
        self.size = octree_size
        self.bits = octree_size.bit_length() - 1
        self.mask = octree_size - 1
        self.node_pos = [tuple(float(c) for c in p) for p in node_pos]
        self.num_nodes = len(self.node_pos)
        self.neighbors = [sorted({int(m) for m in nb} - {n}) for n, nb in enumerate(neighbors)]
        self.move_to = move_to
        self.visibility = list(visibility)
        self.cameras = list(cameras)
        self.num_objects = len(self.cameras)
        self.all_found = (1 << self.num_objects) - 1
        self.reward = reward
        self.motion = motion or MotionConfig()
        self.res = float(res)
        self.up = tuple(float(c) for c in up)  # world up in grid coordinates (views keep it: no roll)
        self.rng = rng
        self.cos_tol = None if find_facing_tol_deg is None else math.cos(math.radians(find_facing_tol_deg))
        if dist_m is None:  # straight lines
            self.dist_m = [[math.dist(a, b) * self.res for b in self.node_pos] for a in self.node_pos]
        else:  # travel lengths (genmos.planner.paths); no path = a long way (such nodes are unreachable)
            d = np.asarray(dist_m, dtype=float)
            if d.shape != (self.num_nodes, self.num_nodes):
                raise ValueError(f"dist_m must be {self.num_nodes} x {self.num_nodes}, got {d.shape}")
            self.dist_m = np.where(np.isfinite(d), d, _NO_PATH_M).tolist()
        self.root_detected = 0  # detections of the last real observation (at the root: no history yet)
        self.root_node = 0  # the robot's node at the root
        self.root_find_blocked = False  # the last real action was a Find that found nothing
        # looks of root_node that are the camera's own view: not offered at the root. Looking again
        # from the same pose sees the same scene (a real detector's miss repeats), and a step that
        # changes nothing but costs little would otherwise win whenever every plan's value is
        # negative (a thin belief: the robot stood still until its step limit)
        self.root_still: frozenset[int] = frozenset()
        self.find_needs_detection = True
        self.unreachable = frozenset(int(n) for n in unreachable)  # nodes a move to is not offered
        self._obs = {}
        self._views = {}
        plus_x = View.toward(1.0, 0.0, 0.0, self.up)
        self.set_views([[plus_x] for _ in range(self.num_nodes)])

    def set_views(self, views: Sequence[Sequence[View]], masses: Sequence | None = None,
                  cover: Sequence | None = None, block_totals: np.ndarray | None = None) -> None:
        """Install the look directions (see the class doc) and rebuild the action sets.

        ``cover[n][k]``: optional (block ids (B,), masses (B, objects)) of the belief blocks view
        (n, k) sees, None for a view seeing nothing; ``block_totals[b, j]``: object j's whole mass in
        block b. With both, the view-sequence leaf value (``genmos.planner.leaf_value``) counts the
        mass that overlapping views share once; without, every view's mass is its own."""
        if len(views) != self.num_nodes or any(len(v) < 1 for v in views):
            raise ValueError("views needs at least one View per graph node")
        self.views = [list(v) for v in views]
        if masses is None:
            masses = [[[0.0] * self.num_objects for _ in v] for v in views]
        self.masses = [[list(map(float, m)) for m in node] for node in masses]
        if (cover is None) != (block_totals is None):
            raise ValueError("cover and block_totals go together")
        if cover is not None and [len(c) for c in cover] != [len(v) for v in self.views]:
            raise ValueError("cover needs one entry per view")
        self.cover = None if cover is None else [list(c) for c in cover]
        self.block_totals = block_totals
        self.moves = [[Move(n, k) for k in range(len(self.views[n]))] for n in range(self.num_nodes)]
        self.actions = []
        for n in range(self.num_nodes):
            targets = self.neighbors[n] if self.move_to == "neighbors" else [m for m in range(self.num_nodes) if m != n]
            targets = [m for m in targets if m not in self.unreachable]
            self.actions.append([FIND] + self.moves[n] + [self.moves[m][0] for m in targets])
        self.moves_only = [acts[1:] for acts in self.actions]
        self.all_actions = [FIND] + [a for node in self.moves for a in node]
        self._rollout_cache = {}

    def legal_actions(self, node: int, detected: int) -> list:
        """Actions at ``node`` after an observation with ``detected`` bits: Find is legal only
        right after a detection when ``find_needs_detection`` (else always)."""
        if detected or not self.find_needs_detection:
            return self.actions[node]
        return self.moves_only[node]

    def move_action(self, node: int, look: int = 0) -> Move:
        return self.moves[node][look]

    # --- geometry -----------------------------------------------------------------
    def cell_center(self, cell: int) -> tuple[float, float, float]:
        b, m = self.bits, self.mask
        return ((cell >> (2 * b)) + 0.5, ((cell >> b) & m) + 0.5, (cell & m) + 0.5)

    def flat(self, keys: np.ndarray) -> np.ndarray:
        """Flat cell indices of keys (N,3) at this problem's level."""
        keys = np.asarray(keys, dtype=np.int64)
        return (keys[:, 0] << (2 * self.bits)) | (keys[:, 1] << self.bits) | keys[:, 2]

    def view_at(self, node: int, cell: int) -> View:
        """The (cached) view from ``node`` toward the centre of ground ``cell``."""
        key = (node, cell)
        v = self._views.get(key)
        if v is None:
            p = self.node_pos[node]
            c = self.cell_center(cell)
            v = View.toward(c[0] - p[0], c[1] - p[1], c[2] - p[2], self.up)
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

    def move_time_s(self, node: int, view: View, to_node: int, to_view: View) -> float:
        """Seconds a Move takes: travel meters (``dist_m``) / linear_speed + rotation / angular_speed."""
        m = self.motion
        return self.dist_m[node][to_node] / m.linear_speed + view.rotation_to(to_view) / m.angular_speed

    def move_cost(self, node: int, view: View, to_node: int, to_view: View) -> float:
        """Cost (positive) of a Move: ``step_cost + cost_per_s x move_time_s``."""
        r = self.reward
        return r.step_cost + r.cost_per_s * self.move_time_s(node, view, to_node, to_view)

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

    def rollout_weights(self, node: int, found: int) -> tuple[list, list[float]]:
        """(Move actions legal at ``node``, cumulative weights): the belief mass of the unfound
        objects each Move's view sees at planning time, per second of its motion (+ a floor)."""
        key = (node, found)
        c = self._rollout_cache.get(key)
        if c is None:
            acts = self.actions[node][1:]
            here = self.views[node][0]
            w, acc = [], 0.0
            for a in acts:
                mass = sum(m for j, m in enumerate(self.masses[a.node][a.look]) if not found >> j & 1)
                t = self.move_time_s(node, here, a.node, self.views[a.node][a.look])
                acc += 1e-3 + mass / (1.0 + t)
                w.append(acc)
            c = self._rollout_cache[key] = (acts, w)
        return c


class MosTransitionModel(pomdp_py.TransitionModel):
    """Deterministic T(s' | s, a).

    Move(n, k): robot at n, look k, view ``views[n][k]`` (independent of the
    target cells); Find: adds every unfound object in view (and facing, if a
    tolerance is set); terminal s: s' = s.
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
            return MosState(state.node, state.view, state.found | newly, state.objs, state.look)
        n, k = action.node, action.look
        return MosState(n, p.views[n][k], state.found, state.objs, k)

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
    """R(s, a, s'): Find: r_find_correct per newly found object, r_find_wrong if none,
    minus step_cost; Move: -(step_cost + cost_per_s x seconds of motion (meters /
    linear_speed + rotation / angular_speed)); 0 from a terminal s."""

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
        return -p.move_cost(state.node, state.view, action.node, next_state.view)


class MosPolicyModel(pomdp_py.RolloutPolicy):
    """Legal actions (``SearchProblem.legal_actions``): the looks at the current node, Moves to
    the other nodes (``move_to``) and, right after an observation that detected an unfound
    target, Find; at the root not after a real Find that found nothing (the model cannot
    tell why it failed, e.g. a wrong location: from the same view it would fail again), and
    no Move to the view the camera is at (``SearchProblem.root_still``).
    Everything here reads the history (the robot's own actions and
    observations), never the hidden target cells; the node of a history is that of its last
    Move (the root's node without one), its detections those of its last observation (the
    real last observation at the root).

    Rollout per ``kind``: ``heuristic``: Find when legal; else a Move drawn with probability
    proportional to the belief mass its view sees per second of motion
    (``SearchProblem.rollout_weights``, from the belief at planning time). ``random``:
    uniform over the legal actions. ``target`` (peeks, for comparison): Find when legal;
    else a Move whose view sees an unfound target cell of the rollout's state (random among
    them), else as ``heuristic``: the rollout knows where the targets are, the tree does not.
    """

    def __init__(self, problem: SearchProblem, kind: str = "heuristic"):
        if kind not in ("heuristic", "random", "target", "sequence"):
            raise ValueError(f"unknown rollout policy {kind!r}")
        self.p = problem
        self.kind = kind

    def _detected(self, history) -> int:
        return history[-1][1].detected if history else self.p.root_detected

    def get_all_actions(self, state=None, history=None):
        p = self.p
        if state is not None:
            node = state.node
        else:
            node = p.root_node
            for a, _ in reversed(history or ()):
                if not a.is_find:
                    node = a.node
                    break
        if history:
            return p.legal_actions(node, self._detected(history))
        acts = p.moves_only[node] if p.root_find_blocked else p.legal_actions(node, self._detected(history))
        if p.root_still:  # the real robot does not re-take the view it is at (see SearchProblem.root_still)
            out = [a for a in acts if a.is_find or a.node != node or a.look not in p.root_still]
            return out or acts
        return acts

    def rollout(self, state: MosState, history=None) -> MosAction:
        p = self.p
        rnd = p.rng.random
        detected = self._detected(history)
        if self.kind == "random" or state.found == p.all_found:
            acts = p.legal_actions(state.node, detected)
            return acts[int(rnd() * len(acts))]
        if detected & ~state.found:
            return FIND
        acts, cum = p.rollout_weights(state.node, state.found)
        if self.kind == "target":
            good = [a for a in acts if any(not state.found >> j & 1 and p.in_view(a.node, p.views[a.node][a.look], j,
                                                                               state.objs[j])
                                           for j in range(p.num_objects))]
            if good:
                return good[int(rnd() * len(good))]
        i = bisect.bisect_right(cum, rnd() * cum[-1])
        return acts[min(i, len(acts) - 1)]


class BeliefSampler(pomdp_py.GenerativeDistribution):
    """Joint-state belief for the planner: the robot state is known, object cells are
    independent draws from each unfound object's octree belief at the problem's level
    (found objects get -1).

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
                keys = b.sample(n, level=self.p.level, rng=self.np_rng)
                cols.append(self.p.flat(keys).tolist())
        self._buf = list(zip(*cols))
        self._buf.reverse()

    def random(self) -> MosState:
        if not self._buf:
            self._refill()
        return MosState(self.node, self.view, self.found, self._buf.pop())

    def mpe(self):
        raise NotImplementedError("BeliefSampler is a sampler; query the octree beliefs for the MPE")
