"""HierarchicalAgent: 2D global search over a whole floor + one 3D local SearchAgent at a time.

Same method surface as :class:`genmos.planner.agent.SearchAgent` (``update_region``,
``set_planner``, ``plan``, ``update``, ``mark_unreachable``, ``object_beliefs``, ``robot_state``,
``object_ids``, ``found``, ``done``, ``has_planner``, ``region``, ``beliefs``, ``cameras``,
``graph``, ``robot_node``, ``unreachable_nodes``), so the server hosts it without special cases.

Phases:

- **global**: ``plan`` samples / keeps the topological graph (``genmos.planner.topo_graph``),
  plans on the global POMDP (``genmos.planner.global_pomdp``) and returns a
  :class:`~genmos.planner.agent.PlannedMove` to a place (camera at ``camera_height``, level,
  looking toward the most probable column within the camera's range), a
  :class:`~genmos.planner.agent.PlannedFind` (right after an observation that detected an unfound
  target, without planning: the detected targets at their detected box centers, else at their most
  probable labeled coarse voxel), or a
  :class:`PlannedStay`: search the square local region (``local_size``, the region's height)
  around the robot's place. A stay makes the agent wait for the local region's cloud.
- **local**: the next ``update_region`` (or, if no cloud came, the next ``update`` / ``plan``,
  from the points already received) builds a flat :class:`SearchAgent` over the local region for
  the unfound targets, with its planning model (view graph, node visibility, path lengths) so the
  first local plan does not pay the region's set-up; its prior per ground cell is the 2D belief of the cell's column spread
  over the column's local cells, times the local occupancy prior's relative weight within the
  column where configured (each column keeps exactly its 2D mass). ``plan`` delegates to it
  until its targets are found, every unfound target's probability of being in the region
  (:meth:`HierarchicalAgent.local_mass`, from the local belief's likelihood) fell below
  ``local_exit_fraction`` x its value at entry, or ``local_max_steps`` local actions ran; then
  the local agent is dropped (one local octree at a time) and planning is global again.

The stay model (``hierarchical.stay_model``): the global POMDP prices a stay and says how likely
it finds a target of the region. ``fixed``: ``step_cost + cost_per_s x stay_cost_s`` and the
detector's detection probability. ``learned`` (the high-level model of what the low level
achieves, calibrated on this search): when a local search ends, its cost (the local model's cost of
every local action: ``step_cost + cost_per_s x`` motion seconds per move, ``step_cost`` per Find)
and, per target unfound at entry, the detection probability that explains its region's 2D mass
change, ``q = (m0 - m1) / (m0 (1 - m1))`` (``m0``, ``m1``: the 2D mass of the region at entry and
at exit, from ``m1 = m0 (1 - q) / (1 - m0 q)``; 1 when it was found; clipped to [0, 1]) are kept;
the model's stay cost and probability are their means, the fixed values counting as one prior
search (:meth:`HierarchicalAgent.stay_model`).

Every observation updates the 2D beliefs from the coarse grid's field of view
(``genmos.planner.global2d``) outside the local search's columns; during local search it also
updates the local agent, and the columns the local region covers take the local observation
projected down instead: ``b'(c) ∝ b(c) L(c)`` with ``L(c)`` the ratio of the local belief's
unnormalised mass in column ``c`` after to before the update (the local prior holds each column's
2D mass, so this is the column likelihood of the fine observation under the local prior's
distribution within the column: 0.1 m occlusion instead of 0.3 m, which would see past a sofa's
back or into a shelf). The 2D belief inside the footprint, normalised, is then the local belief's
column marginal. ``hierarchical.local_projection: coarse`` keeps the coarse update there too. The clouds
received are kept once per local-resolution voxel (bounded by the region's volume) to build
local agents. Randomness: one numpy Generator seeded from ``config.seed``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from genmos.config import AgentConfig, OccupancyPrior, PlannerConfig
from genmos.errors import (
    InvalidInputError,
    PlannerNotSetError,
    SearchFinishedError,
    UnknownObjectError,
)
from genmos.octree._checks import check_cloud
from genmos.octree.belief import OctreeBelief
from genmos.octree.camera import FrustumCamera
from genmos.octree.observation import Detection, VolumetricObservation, build_observations
from genmos.planner.agent import (
    AgentSurface,
    BeliefVoxels,
    ObservationSummary,
    PlannedFind,
    PlannedMove,
    RobotState,
    SearchAgent,
    _check_pose,
    look_pose,
)
from genmos.planner.global2d import GlobalLevel
from genmos.planner.global_pomdp import GFIND, GLOBAL_PLANNERS, GAction, GlobalProblem
from genmos.planner.pomdp import detection_probability
from genmos.planner.topo_graph import TopoGraph, covered_mass, sample_topo_graph

_FAILED_FIND_FACTOR = 1e-3


@dataclass
class PlannedStay:
    """Search the local region centred at ``center_world`` (3,) of size ``size_m`` (3,) locally.
    Not a motion: the robot stays; the server asks for the region's cloud (ListenServer)."""

    center_world: np.ndarray
    size_m: np.ndarray
    stats: dict = field(default_factory=dict)
    action: GAction | None = field(default=None, repr=False)


def _is_global(planned) -> bool:
    return isinstance(planned, PlannedStay) or isinstance(getattr(planned, "action", None), GAction)


class HierarchicalAgent(AgentSurface):
    """One robot's hierarchical search (module doc). Raises the typed errors of ``genmos.errors``
    before building or changing anything."""

    def __init__(self, config: AgentConfig, cloud_world, camera_pose7):
        if not isinstance(config, AgentConfig):
            raise InvalidInputError(f"config must be an AgentConfig, got {type(config).__name__}")
        cloud = check_cloud(cloud_world)
        pose = _check_pose(camera_pose7)
        if config.search_region.center is None:
            config = config.with_center(tuple(float(x) for x in pose[:3]))
        self.config = config
        h = config.hierarchical
        self.hconfig = h
        self.level = GlobalLevel(config, cloud)
        self.region = self.level.region
        self.beliefs = self.level.beliefs
        self._ids = [o.id for o in config.objects]
        self._index = {oid: j for j, oid in enumerate(self._ids)}
        self.cameras: dict[str, FrustumCamera] = {}
        self.likelihoods: dict[str, tuple[float, float]] = {}
        self.occlusion: dict[str, bool] = {}
        self._p_detect: list[float] = []
        for oid in self._ids:
            det = config.detector(oid)
            self.cameras[oid] = FrustumCamera(fov_deg=det.fov_deg, aspect=det.aspect, near=det.near, far=det.far)
            a, b = det.likelihoods()
            self.likelihoods[oid] = (a, b)
            self.occlusion[oid] = det.occlusion
            self._p_detect.append(detection_probability(a, b, det.true_positive))
        self.rng = np.random.default_rng(config.seed)
        self.local_side = config.local_size()
        self._side_cells = max(1, round(self.local_side / self.level.res))
        self.camera_height = float(pose[2] if h.camera_height is None else h.camera_height)
        self._pose = pose
        self._found: set[str] = set()
        self._points = np.zeros((0, 3), dtype=np.float32)
        self._keep_points(cloud)
        self.local: SearchAgent | None = None
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._local_entry: dict[str, float] = {}
        self._local_steps = 0
        self._local_exit = False
        self._local_cost = 0.0
        self.stay_costs: list[float] = []  # the cost of every local search completed (learned stay model)
        self.stay_detections: list[float] = []  # q per (local search, target unfound at its entry)
        self.local_regions: list[tuple[np.ndarray, np.ndarray]] = []  # (center, size) of each local search
        self._planner_config: PlannerConfig | None = None
        self.global_planner = None
        self.topo: TopoGraph | None = None
        self._node = 0
        self._topo_version = -1
        self.graph_resamples = 0
        self.last_detected = 0
        self._last_dets: dict[str, Detection] = {}
        self._last_labeled_world: dict[str, np.ndarray] = {}
        self._resample()

    # --- properties (SearchAgent's surface) -------------------------------------------
    @property
    def has_planner(self) -> bool:
        return self._planner_config is not None

    @property
    def phase(self) -> str:
        """``global``, ``awaiting_region`` (a stay was planned, no local agent yet) or ``local``."""
        return "local" if self.local is not None else ("awaiting_region" if self._pending is not None else "global")

    @property
    def graph(self):
        """The local agent's view graph during local search, else the topological graph."""
        return self.local.graph if self.local is not None else self.topo

    @property
    def robot_node(self) -> int:
        return self.local.robot_node if self.local is not None else self._node

    @property
    def unreachable_nodes(self) -> list[int]:
        return self.local.unreachable_nodes if self.local is not None else sorted(self.topo.unreachable)

    @property
    def nbytes(self) -> int:
        """Bytes of the grids held: the global level, the kept points, the local agent's beliefs and occupancy."""
        n = self.level.nbytes + self._points.nbytes
        if self.local is not None:
            n += sum(sum(v.nbytes for v in b.levels) for b in self.local.beliefs.values())
            n += sum(a.nbytes for a in vars(self.local.occupancy).values() if isinstance(a, np.ndarray))
        return int(n)

    def _unfound(self) -> list[str]:
        return [oid for oid in self._ids if oid not in self._found]

    # --- region / planner ---------------------------------------------------------------
    def _keep_points(self, cloud: np.ndarray) -> None:
        """Keep one point per local-resolution voxel inside the region (bounded by its volume)."""
        _, inside = self.region.world_to_grid(cloud)
        pts = cloud[inside]
        if not len(pts):
            return
        res = self.config.search_region.res
        allp = np.concatenate([self._points, pts.astype(np.float32)])
        vox = np.floor(allp / res).astype(np.int64)
        _, first = np.unique(vox, axis=0, return_index=True)
        self._points = allp[np.sort(first)]

    def update_region(self, cloud_world) -> int:
        """Merge a cloud into the global occupancy (and the local agent's); with a stay pending,
        build the local agent. Returns the number of points inside the whole region."""
        cloud = check_cloud(cloud_world)
        inside = self.level.insert(cloud)
        self._keep_points(cloud)
        if self.local is not None:
            self.local.update_region(cloud)
        elif self._pending is not None:
            self._build_local()
        return int(inside)

    def set_planner(self, planner_config: PlannerConfig) -> None:
        """The local 3D planner (``planner_config``) and the global one (``hierarchical.planner``)."""
        if not isinstance(planner_config, PlannerConfig):
            raise InvalidInputError(f"planner_config must be a PlannerConfig, got {type(planner_config).__name__}")
        self._planner_config = planner_config
        self.global_planner = GLOBAL_PLANNERS[self.hconfig.planner](self.hconfig, planner_config.discount, self.rng)
        if self.local is not None:
            self.local.set_planner(planner_config)

    # --- the topological graph -----------------------------------------------------------
    def _robot_cell(self) -> np.ndarray:
        ij, _ = self.level.column_of(self._pose[:3][None])
        return ij[0]

    def _probs(self) -> list[np.ndarray]:
        return [self.beliefs[oid].p for oid in self._unfound()]

    def _resample(self) -> None:
        h = self.hconfig
        free = self.level.free_floor()
        self.topo = sample_topo_graph(free, self._probs(), self._robot_cell(), self.level.res, h.num_places,
                                      h.place_sep, h.min_degree, h.max_degree, self._side_cells, self.rng)
        g = self.topo
        g.positions_world = self.level.column_centers_world(g.cells, self.camera_height)
        if g.num_nodes < 2:
            g.notes.append("view_graph_small: the topological graph has only the robot's place (no free, "
                           "reachable floor column found at hierarchical.place_sep); check base_height / base_radius")
        self._node = 0
        self._topo_version = self.level.floor_version
        self.graph_resamples += 1

    def _prepare_global(self) -> None:
        g = self.topo
        cell = self._robot_cell()
        d = np.abs(g.cells - cell).max(axis=1)
        near = int(np.argmin(d))
        covered = covered_mass(self._probs(), g.cells, self._side_cells)
        if (d[near] > 1 or self._topo_version != self.level.floor_version
                or covered < self.hconfig.resample_threshold * g.covered_at_sampling):
            self._resample()
        else:
            self._node = near

    def _problem(self) -> GlobalProblem:
        g = self.topo
        unfound = set(self._unfound())
        pd = float(np.mean([self._p_detect[j] for j, oid in enumerate(self._ids) if oid in unfound]))
        cost, q = self.stay_model(pd)
        return GlobalProblem(self.region.octree_size, g.cells, g.edges, g.dist, self._side_cells, q,
                             self.config.reward, self.config.motion, self.hconfig.stay_cost_s, len(self._ids),
                             g.unreachable, stay_cost=cost)

    def stay_model(self, p_detect: float) -> tuple[float, float]:
        """(cost, detection probability) of a stay in the global model (module doc); ``p_detect``:
        the detector's probability, the fixed model's and the learned model's prior."""
        r = self.config.reward
        cost0 = r.step_cost + r.cost_per_s * self.hconfig.stay_cost_s
        if self.hconfig.stay_model == "fixed":
            return cost0, p_detect
        return (float((cost0 + sum(self.stay_costs)) / (1 + len(self.stay_costs))),
                float((p_detect + sum(self.stay_detections)) / (1 + len(self.stay_detections))))

    # --- planning ----------------------------------------------------------------------------
    def plan(self, cancel: Callable[[], bool] | None = None):
        """The next action: the local agent's while searching locally, else the global level's
        (module doc). Raises PlannerNotSetError, SearchFinishedError."""
        if self._planner_config is None:
            raise PlannerNotSetError("no planner: call set_planner first")
        if self.done:
            raise SearchFinishedError("every target is already found")
        if self._pending is not None and self.local is None:
            self._build_local()  # the client sent no cloud for the local region: use the points received
        if self.local is not None and self._local_exit:
            self._leave_local()
        if self.local is not None:
            planned = self.local.plan(cancel)
            planned.stats = {**planned.stats, "phase": "local"}
            return planned

        self._prepare_global()
        found = sum(1 << self._index[oid] for oid in self._found)
        probs = [self.beliefs[oid].p if oid not in self._found else None for oid in self._ids]
        if self.last_detected & ~found:  # a real detection: declare it (its box) without planning
            return self._planned_find(GFIND, {"num_sims": 0, "planning_time_s": 0.0, "max_depth": 0,
                                              "stopped_early": False, "phase": "global"})
        act = self.global_planner.plan(self._problem(), probs, self._node, found, self.last_detected, cancel)
        stats = {**self.global_planner.last_stats, "phase": "global"}
        if act.kind == "move":
            return self._planned_move(act, stats)
        if act.kind == "find":
            return self._planned_find(act, stats)
        c = self.level.column_centers_world(self.topo.cells[self._node][None], float(self.region.center[2]))[0]
        size = np.array([self.local_side, self.local_side, float(self.config.search_region.region_size[2])])
        self._pending = (c, size)
        return PlannedStay(c, size, stats, act)

    def _planned_move(self, act: GAction, stats: dict) -> PlannedMove:
        g = self.topo
        pos = g.positions_world[act.node]
        p = np.sum(self._probs(), axis=0)
        ii, jj = np.mgrid[0:p.shape[0], 0:p.shape[1]]
        far = max(self.cameras[oid].far for oid in self._unfound()) / self.level.res
        i, j = g.cells[act.node]
        near = ((ii - i) ** 2 + (jj - j) ** 2 <= far ** 2) & (((ii - i) ** 2 + (jj - j) ** 2) > 0)
        w = np.where(near, p, -1.0)
        k = np.unravel_index(int(np.argmax(w)), w.shape)
        target = self.level.column_centers_world(np.array([k]), float(self.region.center[2]))[0]
        pose = look_pose(pos, target)
        d = g.dist[self._node, act.node]
        r, m = self.config.reward, self.config.motion
        cost = r.step_cost + r.cost_per_s * (float(d) if np.isfinite(d) else 0.0) / m.linear_speed
        return PlannedMove(int(act.node), pose, float(cost), stats, act)

    def _planned_find(self, act: GAction, stats: dict) -> PlannedFind:
        ids, locs = [], {}
        for oid in self._unfound():
            if not self.last_detected >> self._index[oid] & 1:
                continue
            d = self._last_dets.get(oid)
            if d is not None and d.box_center is not None:
                locs[oid] = np.asarray(d.box_center, dtype=float)
            else:
                w = self._last_labeled_world.get(oid)
                if w is None or not len(w):
                    continue
                cols, _ = self.level.column_of(w)
                pr = self.beliefs[oid].p[np.clip(cols[:, 0], 0, None), np.clip(cols[:, 1], 0, None)]
                locs[oid] = w[int(np.argmax(pr))]
            ids.append(oid)
        return PlannedFind(ids, locs, stats, act)

    # --- local search ---------------------------------------------------------------------------
    def _local_config(self, center: np.ndarray, size: np.ndarray, unfound: list[str]) -> AgentConfig:
        data = self.config.model_dump()
        data["search"] = "flat"
        data["search_region"]["center"] = tuple(float(x) for x in center)
        data["search_region"]["region_size"] = tuple(float(x) for x in size)
        data["objects"] = [{**o, "prior": None} for o in data["objects"] if o["id"] in unfound]
        data["detectors"] = {k: v for k, v in data["detectors"].items() if k in unfound}
        vg = data["view_graph"]
        if vg["reach_min"] is not None:  # the reach box within the local box's footprint
            lo, hi = center - size / 2, center + size / 2
            rlo = np.asarray(vg["reach_min"], float)
            rhi = np.asarray(vg["reach_max"], float)
            rlo[:2] = np.maximum(rlo[:2], lo[:2])
            rhi[:2] = np.maximum(np.minimum(rhi[:2], hi[:2]), rlo[:2])
            vg["reach_min"], vg["reach_max"] = tuple(rlo.tolist()), tuple(rhi.tolist())
        data["seed"] = int(self.rng.integers(2**62))
        data["hierarchical"] = self.config.hierarchical.model_dump()
        return AgentConfig.model_validate(data)

    def _build_local(self) -> None:
        center, size = self._pending
        unfound = self._unfound()
        cfg = self._local_config(center, size, unfound)
        pts = self._points
        inside = np.all(np.abs(pts - center) <= size / 2 + self.config.search_region.res, axis=1)
        cloud = pts[inside] if inside.any() else (center - [0.0, 0.0, size[2]])[None].astype(np.float32)
        local = SearchAgent(cfg, cloud, self._pose)
        reg = local.region
        S = reg.octree_size
        keys = np.argwhere(reg.region_mask())
        cols, ok = self.level.column_of(reg.grid_to_world(keys))
        S2 = self.region.octree_size
        flat = np.where(ok, np.clip(cols[:, 0], 0, S2 - 1) * S2 + np.clip(cols[:, 1], 0, S2 - 1), 0)
        occ_weighted = self.config.search_region.prior_from_occupancy or any(
            isinstance(o.prior, OccupancyPrior) for o in self.config.objects)
        for oid in unfound:
            p2 = self.beliefs[oid].p.ravel()
            if occ_weighted:
                w = local.beliefs[oid].prob_grid(0)[keys[:, 0], keys[:, 1], keys[:, 2]]
            else:
                w = np.ones(len(keys))
            w = np.where(ok, w, 0.0)
            col_w = np.bincount(flat, weights=w, minlength=S2 * S2)
            vals = np.zeros((S, S, S))
            share = np.divide(w, col_w[flat], out=np.zeros_like(w), where=col_w[flat] > 0)
            vals[keys[:, 0], keys[:, 1], keys[:, 2]] = p2[flat] * share
            if vals.sum() <= 0:  # no 2D mass here: a uniform local prior
                vals[keys[:, 0], keys[:, 1], keys[:, 2]] = 1.0
            local.beliefs[oid] = OctreeBelief(S, region_mask=reg.region_mask(), values=vals)
        local._resample_graph()  # the view graph follows the replaced beliefs
        local.set_planner(self._planner_config)
        local.prepare_planning()  # the region's set-up (view visibility, paths) here, not in the first plan
        self._local_map = (keys, flat, ok)
        cols_in = np.zeros(S2 * S2, dtype=bool)
        cols_in[flat[ok]] = True
        self._local_cols = cols_in.reshape(S2, S2)
        lo, hi = self.level.footprint_slices(center, size[0])
        self._local_entry = {oid: self.level.mass_in(oid, lo, hi) for oid in unfound}
        self._local_log_z = {oid: float(local.beliefs[oid].log_normalizer) for oid in unfound}
        self._local_box = (lo, hi)
        self._local_steps = 0
        self._local_cost = 0.0
        self._local_exit = False
        self.local = local
        self._pending = None
        self.local_regions.append((center.copy(), size.copy()))

    def _local_columns(self, oid: str) -> tuple[np.ndarray, float]:
        """(the local belief's probability per 2D column (S2 * S2,), its log normaliser)."""
        keys, flat, ok = self._local_map
        b = self.local.beliefs[oid]
        pr = b.prob_grid(0)[keys[:, 0], keys[:, 1], keys[:, 2]]
        S2 = self.region.octree_size
        return np.bincount(flat[ok], weights=pr[ok], minlength=S2 * S2), float(b.log_normalizer)

    def _project_local(self, oid: str, before: tuple[np.ndarray, float], after: tuple[np.ndarray, float]) -> None:
        """Multiply the local region's columns of the 2D belief by the local update's column likelihood."""
        (p0, z0), (p1, z1) = before, after
        inside = self._local_cols.ravel() & (p0 > 0)
        lik = np.ones_like(p0)
        lik[inside] = p1[inside] / p0[inside] * np.exp(z1 - z0)
        b = self.beliefs[oid]
        post = b.p * lik.reshape(b.p.shape)
        total = post.sum()
        if np.isfinite(total) and total > 0:
            b.p = post / total

    def _check_local_exit(self) -> None:
        loc = self.local
        unfound = [oid for oid in loc.object_ids if oid not in self._found]
        if not unfound or self._local_steps >= self.hconfig.local_max_steps:
            self._local_exit = True
            return
        f = self.hconfig.local_exit_fraction
        self._local_exit = all(self.local_mass(oid) < f * self._local_entry.get(oid, 0.0) for oid in unfound)

    def local_mass(self, oid: str) -> float:
        """P(target in the local region) after the local observations: ``m0 r / (m0 r + 1 - m0)``, with
        ``m0`` the 2D mass of the region at entry and ``r`` the ratio of the local belief's unnormalised
        mass now to at entry (the likelihood of the local observations; outside the region it is 1)."""
        m0 = self._local_entry.get(oid, 0.0)
        r = float(np.exp(self.local.beliefs[oid].log_normalizer - self._local_log_z[oid]))
        return m0 * r / (m0 * r + 1.0 - m0) if m0 < 1.0 else 1.0

    def _leave_local(self) -> None:
        """Drop the local agent; record its cost and per-target detection probability (module doc)."""
        lo, hi = self._local_box
        for oid, m0 in self._local_entry.items():
            if oid in self._found:
                q = 1.0
            elif m0 <= 0.0:
                continue
            else:
                m1 = self.level.mass_in(oid, lo, hi)
                q = (m0 - m1) / (m0 * (1.0 - m1)) if m1 < 1.0 else 0.0
            self.stay_detections.append(float(np.clip(q, 0.0, 1.0)))
        self.stay_costs.append(self._local_cost)
        self.local = None
        self._local_exit = False
        self.last_detected = 0

    # --- observations ----------------------------------------------------------------------------
    def update(self, camera_pose7, detections: Iterable[Detection] = (), objects_found: Sequence[str] = (),
               action=None) -> ObservationSummary:
        """Update the 2D beliefs (and the local agent's) from the camera at ``camera_pose7``; mark
        ``objects_found``. Raises InvalidPoseError, UnknownObjectError, InvalidInputError first."""
        pose = _check_pose(camera_pose7)
        dets, found_new = self._checked_observation(detections, objects_found)
        if action is not None and not isinstance(action, (PlannedMove, PlannedFind, PlannedStay)):
            raise InvalidInputError(f"action must be a planned action, got {type(action).__name__}")
        if self._pending is not None and self.local is None and isinstance(action, PlannedStay):
            self._build_local()  # a stay reported without a cloud for the region: use the points received
        unfound = self._unfound()
        obs = {}
        for flag in (True, False):
            group = {oid: self.cameras[oid] for oid in unfound if self.occlusion[oid] == flag}
            if group:
                obs.update(build_observations(self.region, self.level.occupancy, group, pose,
                                              [d for d in dets if d.label in group], occlusion=flag))
        local_ids = ([oid for oid in self.local.object_ids if oid not in self._found]
                     if self.local is not None and self.hconfig.local_projection == "fine" else [])
        if local_ids:  # the local region's columns take the fine observation (module doc), the rest the coarse one
            keep = {oid: ~self._local_cols[o.keys[:, 0], o.keys[:, 1]] for oid, o in obs.items()}
            self.level.observe({oid: VolumetricObservation(o.keys[keep[oid]], o.labeled[keep[oid]])
                                for oid, o in obs.items()}, self.likelihoods)
            before = {oid: self._local_columns(oid) for oid in local_ids}
        else:
            self.level.observe(obs, self.likelihoods)
        if isinstance(action, PlannedFind) and not (local_ids and not _is_global(action)):  # a local Find: the local belief
            for oid in action.object_ids:
                loc = action.locations_world.get(oid)
                if oid in found_new or oid in self._found or loc is None:
                    continue
                lo, hi = self.level.footprint_slices(np.asarray(loc, float), self.level.res)
                self.beliefs[oid].scale_box(lo, np.maximum(hi, lo + 1), _FAILED_FIND_FACTOR)
        summary = None
        if self.local is not None:
            ids = set(self.local.object_ids)
            local_action = action if (action is not None and not _is_global(action)) else None
            summary = self.local.update(pose, [d for d in dets if d.label in ids],
                                        objects_found=[o for o in found_new if o in ids], action=local_action)
            self._local_steps += 1
            for oid in local_ids:
                self._project_local(oid, before[oid], self._local_columns(oid))
            if isinstance(local_action, PlannedMove):
                self._local_cost += float(local_action.expected_cost)
            elif isinstance(local_action, PlannedFind):
                self._local_cost += float(self.config.reward.step_cost)
        self._found.update(found_new)
        self._pose = pose
        detected = 0
        self._last_dets = {d.label: d for d in dets if d.label in obs}
        self._last_labeled_world = {}
        for oid, o in obs.items():
            if o.num_labeled and oid not in self._found:
                detected |= 1 << self._index[oid]
                self._last_labeled_world[oid] = self.region.grid_to_world(o.keys[o.labeled])
        self.last_detected = detected
        if self.local is not None:
            self._check_local_exit()
        if summary is not None:
            num_labeled = {oid: summary.num_labeled.get(oid, 0) for oid in self._ids}
            return ObservationSummary(summary.visible_world, summary.num_visible, num_labeled)
        keys = np.unique(np.concatenate([o.keys for o in obs.values()]), axis=0) if obs else np.zeros((0, 3), int)
        vis = self.region.grid_to_world(keys) if len(keys) else np.zeros((0, 3))
        return ObservationSummary(vis, len(keys), {oid: (obs[oid].num_labeled if oid in obs else 0)
                                                         for oid in self._ids})

    def mark_unreachable(self, planned) -> bool:
        """An aborted move: the local agent's node, or a global place (avoided until resampled)."""
        if self.local is not None and not _is_global(planned):
            return self.local.mark_unreachable(planned)
        if not isinstance(planned, PlannedMove) or not _is_global(planned):
            return False
        n = int(planned.node_id)
        if not (0 <= n < self.topo.num_nodes) or n == self._node:
            return False
        self.topo.unreachable.add(n)
        return True

    # --- reports ------------------------------------------------------------------------------------
    def object_beliefs(self, object_ids: Sequence[str] | None = None, top_k: int | None = None,
                       threshold: float | None = None, level: int = 0) -> dict[str, BeliefVoxels]:
        """The 2D beliefs as voxels: column centers at the region's mid height, edge ``global_res x 2^level``."""
        ids = self._ids if object_ids is None else list(object_ids)
        for oid in ids:
            if oid not in self._index:
                raise UnknownObjectError(f"unknown object id {oid!r}; searched objects: {self._ids}")
        max_level = self.region.max_level
        if not isinstance(level, (int, np.integer)) or not (0 <= level <= max_level):
            raise InvalidInputError(f"level must be an integer in 0..{max_level}, got {level}")
        if top_k is not None and (not isinstance(top_k, (int, np.integer)) or top_k < 0):
            raise InvalidInputError(f"top_k must be an integer >= 0, got {top_k}")
        if threshold is not None and not (np.isfinite(threshold) and 0 <= threshold <= 1):
            raise InvalidInputError(f"threshold must be in [0, 1], got {threshold}")
        out = {}
        for oid in ids:
            v = self.beliefs[oid].values(int(level))
            flat = v.ravel()
            if top_k is not None:
                idx = np.argsort(-flat, kind="stable")[: int(top_k)]
                idx = idx[flat[idx] > 0]
            else:
                thr = 0.0 if threshold is None else float(threshold)
                idx = np.flatnonzero((flat >= thr) & (flat > 0))
            s = v.shape[0]
            ij = np.stack([idx // s, idx % s], axis=1).astype(float) * (1 << level) + ((1 << level) - 1) / 2.0
            centers = self.level.column_centers_world(ij, float(self.region.center[2])) if len(idx) else np.zeros((0, 3))
            out[oid] = BeliefVoxels(centers, self.level.res * (1 << level), flat[idx])
        return out

    def robot_state(self) -> RobotState:
        """The camera pose, found ids and the topological graph (places at camera height, edges)."""
        g = self.topo
        return RobotState(self._pose.copy(), self.found, g.positions_world.copy(), g.edges.copy())
