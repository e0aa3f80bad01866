"""SearchAgent: everything one robot's 3D multi-object search needs (docs/architecture.md).

The agent owns the search region, the occupancy octree, one OctreeBelief per
target, the detection models (camera + alpha/beta per object), the view
graph, the reward parameters, a numpy Generator seeded from ``config.seed``
and the planner. It updates the beliefs (the planner only reads them). Every
public method validates its input before it changes anything and raises the
typed errors of ``genmos.errors``.

Look directions (before planning): for every graph node, up to
``planner.look_directions`` views chosen greedily (over the visible belief
summed in blocks of about far / 5, each at the centre of its visible cells)
from 50 candidates (toward
the 24 level-``score_level`` nodes holding the most belief visible from the
node, plus the 26 axis/diagonal directions), each the one whose frustum (the
first unfound target's camera, level, cached node visibility for occlusion)
holds the most belief of the unfound targets not already covered by the
node's earlier views; when the node sees no belief mass, one view toward the
highest-probability coarse node of any unfound target. The camera is kept
level in the world (no roll: its left axis is horizontal in the world frame, also in a region
rotated with pitch or roll). They are the model's ``views`` (``SearchProblem.set_views``),
and an executed ``Move(n, k)`` turns the camera to exactly ``views[n][k]``.

View graph resampling (before planning): when the robot is not at a node
(within max(res, sep / 2)),
when a node became occupied, or when the belief of the unfound targets in
cells some node sees falls below ``resample_threshold`` times its value right
after the graph was sampled (relative, so mass that no position can see does
not force a resample at every step; a graph seeing < 2% is always resampled).

Aborted moves: :meth:`SearchAgent.mark_unreachable` takes the node of an aborted move out of
the planner's choices (``SearchProblem.unreachable``) until the graph is resampled or the
occupied cells around that node change.

Executed Find: names every unfound target with at least half of its belief
inside the current visible frustum (at least the one with the most mass
there), with its most probable visible cell as the location. A named target
the robot does not confirm found (``objects_found`` of the next update) is
not there: its belief around the declared location drops by 1e-3.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from genmos.config import AgentConfig, PlannerConfig
from genmos.errors import (
    InvalidInputError,
    InvalidPoseError,
    PlannerNotSetError,
    SearchFinishedError,
    UnknownObjectError,
)
from genmos.octree._checks import check_cloud, check_pose7
from genmos.octree.camera import FrustumCamera
from genmos.octree.observation import Detection, apply_observation, build_observations
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.priors import make_belief
from genmos.octree.region import SearchRegion
from genmos.planner.paths import PathMap
from genmos.planner.planners import make_planner
from genmos.planner.pomdp import (
    CameraModel,
    MosAction,
    SearchProblem,
    View,
    detection_probability,
)
from genmos.planner.view_graph import ViewGraph, node_visibility, sample_view_graph

_log = logging.getLogger(__name__)

_TV_RESET = 0.3  # reset the POUCT tree when the coarse belief moved by more than this (total variation)
_RESET_LEVEL = 2
_MIN_COVERED = 0.02  # a graph that sees less belief mass than this is resampled at every plan
_FAILED_FIND_FACTOR = 1e-3  # belief kept where a Find the robot did not confirm was declared
_STILL_RAD = np.radians(1.0)  # a look within this of the camera's own view is not a Move (it stays put)


@dataclass
class PlannedMove:
    """Move the camera to graph node ``node_id`` at world pose ``camera_pose7`` [x y z qx qy qz qw]."""

    node_id: int
    camera_pose7: np.ndarray
    expected_cost: float
    stats: dict = field(default_factory=dict)
    action: MosAction | None = field(default=None, repr=False)


@dataclass
class PlannedFind:
    """Declare ``object_ids`` found at ``locations_world`` (id -> (3,) world m)."""

    object_ids: list[str]
    locations_world: dict[str, np.ndarray]
    stats: dict = field(default_factory=dict)
    action: MosAction | None = field(default=None, repr=False)


@dataclass
class ObservationSummary:
    """What one update used: ``visible_world`` (V,3) voxel centres, ``num_labeled`` per object id."""

    visible_world: np.ndarray
    num_visible: int
    num_labeled: dict[str, int]


@dataclass
class BeliefVoxels:
    centers_world: np.ndarray
    edge_m: float
    probs: np.ndarray


@dataclass
class RobotState:
    camera_pose7: np.ndarray
    found: list
    graph_nodes_world: np.ndarray
    graph_edges: np.ndarray


def _check_pose(pose7) -> np.ndarray:
    """Validated (7,) world pose with its quaternion renormalized (``check_pose7``'s checks)."""
    try:
        p = np.array(pose7, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidPoseError(f"pose must be 7 numbers [x, y, z, qx, qy, qz, qw], got {pose7!r}") from None
    check_pose7(p)
    p[3:] /= np.linalg.norm(p[3:])
    return p


def look_pose(position_world, target_world) -> np.ndarray:
    """World pose7 at ``position_world`` looking at ``target_world`` (camera +x forward, level, no roll)."""
    p = np.asarray(position_world, dtype=float)
    d = np.asarray(target_world, dtype=float) - p
    v = View.toward(float(d[0]), float(d[1]), float(d[2]))
    return np.concatenate([p, Rotation.from_matrix(v.matrix()).as_quat()])


class AgentSurface:
    """The read-only surface every agent shows the server: its object ids (``_ids``, config order),
    the found ones (``_found``), whether all are, and the camera pose (``_pose``, world); and the
    check of an update's detections and found ids against the objects (``_index``)."""

    def _checked_observation(self, detections, objects_found) -> tuple[list, list[str]]:
        """(detections, objects_found) as lists, each checked: Detection objects that validate, with
        labels and found ids among the searched objects (InvalidInputError / UnknownObjectError)."""
        dets = list(detections)
        for d in dets:
            if not isinstance(d, Detection):
                raise InvalidInputError(f"detections must be Detection objects, got {type(d).__name__}")
            d.validate()
            if d.label not in self._index:
                raise UnknownObjectError(f"detection label {d.label!r} is not a searched object {self._ids}")
        found_new = list(objects_found)
        for oid in found_new:
            if oid not in self._index:
                raise UnknownObjectError(f"objects_found names {oid!r}, not a searched object {self._ids}")
        return dets, found_new

    @property
    def object_ids(self) -> list[str]:
        return list(self._ids)

    @property
    def found(self) -> list[str]:
        return [oid for oid in self._ids if oid in self._found]

    @property
    def done(self) -> bool:
        return len(self._found) == len(self._ids)

    @property
    def camera_pose7(self) -> np.ndarray:
        return self._pose.copy()


class SearchAgent(AgentSurface):
    """One robot's search (see the module doc and docs/architecture.md).

    Raises InvalidConfigError / InvalidPointCloudError / InvalidPoseError /
    InvalidInputError before building anything.
    """

    def __init__(self, config: AgentConfig, cloud_world, camera_pose7):
        if not isinstance(config, AgentConfig):
            raise InvalidInputError(f"config must be an AgentConfig, got {type(config).__name__}")
        cloud = check_cloud(cloud_world)
        pose = _check_pose(camera_pose7)
        sr = config.search_region
        self.config = config
        center = pose[:3] if sr.center is None else np.asarray(sr.center, dtype=float)
        self.region = SearchRegion(center, sr.region_size, sr.octree_size, sr.res, sr.rotation)
        self._grid_up = tuple((self.region.R.T @ np.array([0.0, 0.0, 1.0])).tolist())  # world up, grid frame
        self.occupancy = OccupancyOctree(self.region, fill_below=sr.occupancy_fill_height, inflation=sr.inflation)
        self.occupancy.insert_point_cloud(cloud)
        self._ids = [o.id for o in config.objects]
        self._index = {oid: j for j, oid in enumerate(self._ids)}
        self.beliefs = {
            o.id: make_belief(self.region, o.prior, self.occupancy, sr.prior_from_occupancy) for o in config.objects
        }
        self.cameras: dict[str, FrustumCamera] = {}
        self.likelihoods: dict[str, tuple[float, float]] = {}
        self.occlusion: dict[str, bool] = {}
        self._cam_models: list[CameraModel] = []
        for oid in self._ids:
            det = config.detector(oid)
            self.cameras[oid] = FrustumCamera(fov_deg=det.fov_deg, aspect=det.aspect, near=det.near, far=det.far)
            a, b = det.likelihoods()
            self.likelihoods[oid] = (a, b)
            self.occlusion[oid] = det.occlusion
            self._cam_models.append(
                CameraModel(det.fov_deg, det.aspect, det.near / sr.res, det.far / sr.res,
                            detection_probability(a, b, det.true_positive))
            )
        self.reward = config.reward
        self.rng = np.random.default_rng(config.seed)
        self._found: set[str] = set()
        self._pose = pose
        self.planner = None
        self._planner_config: PlannerConfig | None = None
        self.graph: ViewGraph | None = None
        self.problem: SearchProblem | None = None
        self._vis_cache: dict[tuple, bytearray] = {}
        self._vis_version = self.occupancy.version
        self._paths: PathMap | None = None  # travel distances for the occupancy (derived, rebuilt per version)
        self._paths_version = -1
        self._problem_version = -1  # occupancy version the SearchProblem's visibility was computed for
        # cells a box detection labeled from a node position: a detection proves the line of sight
        # even where the occupancy model calls the cell occluded (a partly hidden object)
        self._proven: dict[tuple, np.ndarray] = {}
        self._last_labeled: dict[str, np.ndarray] = {}
        self._graph_version = -1
        # graph node -> occupancy around it when a move there was aborted (the planner skips it)
        self._unreachable: dict[int, bytes] = {}
        self._unreachable_version = -1
        self.last_detected = 0
        self.last_find_newly = 0
        self.graph_resamples = 0
        self._last_find_failed = False  # the last executed action was a Find that found nothing
        self._views_for: set[int] = set()  # nodes whose look directions were chosen for this plan
        self._resample_graph()

    # --- properties (and AgentSurface's) ------------------------------------------
    @property
    def has_planner(self) -> bool:
        return self.planner is not None

    @property
    def found_mask(self) -> int:
        return sum(1 << self._index[oid] for oid in self._found)

    @property
    def robot_node(self) -> int:
        """Graph node the robot is at (valid after ``prepare_planning``)."""
        return self._robot_node

    @property
    def robot_view(self) -> View:
        _, R = self.region.pose_world_to_grid(self._pose)
        return View(R[:, 0], R[:, 1], R[:, 2])

    def planning_beliefs(self, unfound_only: bool = False) -> list:
        """OctreeBeliefs in object order (only the unfound ones with ``unfound_only``)."""
        return [self.beliefs[oid] for oid in self._ids if not (unfound_only and oid in self._found)]

    # --- region / planner ----------------------------------------------------
    def update_region(self, cloud_world) -> int:
        """Merge a later cloud into the occupancy; returns the number of points inside G*."""
        cloud = check_cloud(cloud_world)
        return self.occupancy.insert_point_cloud(cloud)

    def set_planner(self, planner_config: PlannerConfig) -> None:
        """Create the planner named by ``planner_config.type`` (replaces any previous one)."""
        if not isinstance(planner_config, PlannerConfig):
            raise InvalidInputError(f"planner_config must be a PlannerConfig, got {type(planner_config).__name__}")
        self.planner = make_planner(planner_config, self.rng)
        self._planner_config = planner_config
        self.problem = None

    # --- graph and planning model --------------------------------------------
    def _reach_m(self) -> float:
        fars = [self.cameras[oid].far for oid in self._ids if oid not in self._found] or [
            c.far for c in self.cameras.values()
        ]
        return float(max(fars))

    def _plan_occlusion(self) -> bool:
        """Occlusion in the planning model: on if any detector is occlusion-aware."""
        return any(self.occlusion.values())

    def path_map(self) -> PathMap:
        """The travel-distance map of the current occupancy (``genmos.planner.paths``), cached per version."""
        pm = self._paths
        if pm is None or self._paths_version != self.occupancy.version:
            pm = self._paths = PathMap(self.region, self.occupancy, self.config.motion)
            self._paths_version = self.occupancy.version
        return pm

    def _base_can_stand(self, points_world: np.ndarray) -> np.ndarray:
        """bool (N,): a mobile base can stand under each camera position and drive there from the
        robot's position (always True for a free base)."""
        if self.config.motion.base != "mobile":
            return np.ones(len(points_world), dtype=bool)
        robot = self.region.world_to_grid_coords(self._pose[None, :3])[0]
        return self.path_map().reachable_cells(self.region.world_to_grid_coords(points_world), from_grid=robot)

    def _resample_graph(self) -> None:
        self.graph = sample_view_graph(
            self.region,
            self.occupancy,
            self.planning_beliefs(unfound_only=True),
            self._pose[:3],
            self.config.view_graph,
            self._reach_m(),
            self.rng,
            occlusion=self._plan_occlusion(),
            reachable=self._base_can_stand,
        )
        self._graph_version = self.occupancy.version
        self._robot_node = 0
        self._unreachable = {}
        self.problem = None
        self._covered_at_sampling = None
        self.graph_resamples += 1

    # --- unreachable nodes (aborted moves) -----------------------------------------
    @property
    def unreachable_nodes(self) -> list[int]:
        """Graph nodes marked unreachable by aborted moves (cleared when the graph is resampled)."""
        return sorted(self._unreachable)

    def _occupancy_near(self, node: int) -> bytes:
        """The occupied cells within inflation + 2 cells of ``node`` (its "occupancy there")."""
        r = int(np.ceil(self.occupancy.inflation / self.region.res)) + 2
        c = np.floor(self.graph.positions_grid[node]).astype(np.int64)
        S = self.region.octree_size
        lo, hi = np.clip(c - r, 0, S), np.clip(c + r + 1, 0, S)
        return np.packbits(self.occupancy.occupied[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]).tobytes()

    def mark_unreachable(self, planned: PlannedMove | PlannedFind | None) -> bool:
        """Record that the robot aborted ``planned`` (a PlannedMove of the current graph): its node is
        not offered to the planner again until the graph is resampled or the occupancy around that
        node changes. Returns whether a node was marked (Finds and the robot's own node are not)."""
        if not isinstance(planned, PlannedMove) or self.graph is None:
            return False
        n = int(planned.node_id)
        if not (0 <= n < self.graph.num_nodes) or n == self._robot_node:
            return False
        if n not in self._unreachable:
            self._unreachable[n] = self._occupancy_near(n)
            self._unreachable_version = self.occupancy.version
            self.problem = None
        return True

    def _refresh_unreachable(self) -> None:
        """Forget the marks of nodes whose surrounding occupancy changed since they were marked."""
        if not self._unreachable or self._unreachable_version == self.occupancy.version:
            return
        changed = [n for n, sig in self._unreachable.items() if self._occupancy_near(n) != sig]
        for n in changed:
            del self._unreachable[n]
        self._unreachable_version = self.occupancy.version
        if changed:
            self.problem = None

    @staticmethod
    def _position_key(position_world: np.ndarray) -> tuple:
        return tuple(np.round(position_world, 5).tolist())

    def _visibility(self, position_world: np.ndarray) -> bytearray:
        """Cells visible from ``position_world`` within the cameras' range (cached per position and
        occupancy version), plus the cells detections have proven visible from there."""
        if self.occupancy.version != self._vis_version:
            self._vis_cache.clear()
            self._vis_version = self.occupancy.version
        key = self._position_key(position_world)
        v = self._vis_cache.get(key)
        if v is None:
            far = max(c.far for c in self.cameras.values())
            near = min(c.near for c in self.cameras.values())
            v = self._vis_cache[key] = node_visibility(
                self.region, self.occupancy, position_world, far, occlusion=self._plan_occlusion(), near_m=near
            )
            if key in self._proven:
                np.frombuffer(v, dtype=np.uint8)[self._proven[key]] = 1
        return v

    def _node_at(self, position_world) -> int | None:
        """The graph node a camera at ``position_world`` is at (within max(res, sep / 2)), or None."""
        return self.graph.nearest_node(position_world, max(self.region.res, 0.5 * self.config.view_graph.sep))

    def _prove_visible(self, flat_cells: np.ndarray) -> None:
        """Mark ``flat_cells`` (labeled by a detection at the current pose) visible from the graph
        node the robot is at, in the cached visibility the planning model reads."""
        node = self._node_at(self._pose[:3])
        if node is None:
            return
        pos = self.graph.positions_world[node]
        key = self._position_key(pos)
        prev = self._proven.get(key)
        self._proven[key] = flat_cells if prev is None else np.union1d(prev, flat_cells)
        v = self._visibility(pos)
        arr = np.frombuffer(v, dtype=np.uint8)
        if not arr[flat_cells].all():
            arr[flat_cells] = 1
            if self.problem is not None:  # derived caches of the planning model
                self.problem.__dict__.pop("_node_keys", None)
                self.problem.__dict__.pop("_node_geom", None)
                self.problem.__dict__.pop("_node_rel", None)
                self.problem.__dict__.pop("_union_keys", None)

    def _see_proven(self, pose: np.ndarray, obs: dict) -> None:
        """Make the observation from ``pose`` agree with the planning model: cells an earlier
        detection proved visible from the graph node the camera is at (:meth:`_prove_visible`),
        which the planner counts as seen from there, are seen from there, also where the
        occupancy calls them occluded (a frustum cell the occupancy hides becomes a visible one,
        free unless a detection labeled it). Without this, a detection in cells the occupancy
        hides (a false positive behind an obstacle, a partly hidden target) left belief there
        that every view from that node was credited with and no look could lower."""
        if not self._proven:
            return
        node = self._node_at(pose[:3])
        if node is None:
            return
        proven = self._proven.get(self._position_key(self.graph.positions_world[node]))
        if proven is None:
            return
        S = self.region.octree_size
        for o in obs.values():
            occ = o.occluded
            if not occ.shape[0]:
                continue
            seen = np.isin((occ[:, 0] * S + occ[:, 1]) * S + occ[:, 2], proven)
            if seen.any():
                o.keys = np.concatenate([o.keys, occ[seen]])
                o.labeled = np.concatenate([o.labeled, np.zeros(int(seen.sum()), dtype=bool)])
                o.occluded = occ[~seen]

    def prepare_planning(self) -> None:
        """Resample the graph if needed, locate the robot on it, build the SearchProblem."""
        g = self.graph
        node = self._node_at(self._pose[:3])  # a robot near a node is at it
        resample = node is None
        if not resample and self.occupancy.version != self._graph_version:
            free = self.occupancy.is_free(g.positions_world)
            free[node] = True
            resample = not bool(free.all())
            self._graph_version = self.occupancy.version
        if not resample and self.problem is not None:
            cov = self._visible_mass()
            ref = self._covered_at_sampling
            resample = cov < self.config.view_graph.resample_threshold * ref or ref < _MIN_COVERED
        if resample:
            self._resample_graph()
            node = 0
        self._robot_node = node
        self._refresh_unreachable()
        # not ``_vis_version``: an update's detection may already have refreshed the visibility
        # cache for the new occupancy, while the problem still holds the old bytearrays
        if self.problem is not None and self._problem_version != self.occupancy.version:
            self.problem = None
        if self.problem is None:
            pc = self._planner_config or PlannerConfig()
            import random as _random

            self._problem_version = self.occupancy.version
            dist = self.path_map().distances(self.graph.positions_grid, snap=node)
            no_path = [int(m) for m in np.flatnonzero(~np.isfinite(dist[node]))]
            self.problem = SearchProblem(
                self.region.octree_size,
                self.graph.positions_grid.tolist(),
                self.graph.neighbors(),
                [self._visibility(p) for p in self.graph.positions_world],
                self._cam_models,
                self.reward,
                self.region.res,
                _random.Random(0),
                find_facing_tol_deg=pc.find_facing_tol_deg,
                motion=self.config.motion,
                move_to=pc.move_to,
                unreachable=sorted(set(self.unreachable_nodes) | set(no_path)),
                dist_m=dist,
                up=self._grid_up,
            )
            if self.planner is not None:
                self.planner.reset()
            if self._covered_at_sampling is None:
                self._covered_at_sampling = self._visible_mass()

    def _node_keys(self, node: int) -> np.ndarray:
        """(V,) flat ground cells visible from graph ``node`` (cached per SearchProblem)."""
        cache = self.problem.__dict__.setdefault("_node_keys", {})
        k = cache.get(node)
        if k is None:
            k = cache[node] = np.flatnonzero(np.frombuffer(self.problem.visibility[node], dtype=np.uint8))
        return k

    def _block_shift(self, cam: CameraModel) -> int:
        """log2 of the block side (ground cells) the look directions sum belief in: about far / 5."""
        b = self.region.max_level
        return int(min(b, max(1, math.floor(math.log2(max(cam.far / 5.0, 2.0))))))

    def _node_blocks(self, node: int, cam: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The cells visible from ``node`` grouped in blocks of side 2^``_block_shift``:
        (flat cells (V,), block of each (V,), block centres of the visible cells relative to the
        node (B, 3), block ids (B,): flat indices on the grid of blocks); cached per SearchProblem."""
        cache = self.problem.__dict__.setdefault("_node_geom", {})
        key = (node, cam.far)
        g = cache.get(key)
        if g is None:
            flat = self._node_keys(node)
            b = self.region.max_level
            shift = self._block_shift(cam)
            keys = np.stack([flat >> (2 * b), (flat >> b) & ((1 << b) - 1), flat & ((1 << b) - 1)], axis=1)
            bk = keys >> shift
            s1 = self.region.octree_size >> shift
            blk = (bk[:, 0] * s1 + bk[:, 1]) * s1 + bk[:, 2]
            uniq, inv, counts = np.unique(blk, return_inverse=True, return_counts=True)
            rel_c = keys + 0.5 - self.graph.positions_grid[node]
            rel = np.stack([np.bincount(inv, weights=rel_c[:, d], minlength=uniq.size) for d in range(3)], axis=1)
            rel = rel.astype(float) / np.maximum(counts, 1)[:, None]  # (an empty bincount is int)
            g = cache[key] = (flat, inv, rel, uniq)
        return g

    def _visible_mass(self) -> float:
        """Fraction of the unfound targets' belief in cells some graph node sees (``view_graph.visible_mass``)."""
        beliefs = self.planning_beliefs(unfound_only=True)
        if not beliefs:
            return 1.0
        cache = self.problem.__dict__
        if "_union_keys" not in cache:
            S = self.region.octree_size
            union = np.zeros(S**3, dtype=bool)
            for v in self.problem.visibility:
                union |= np.frombuffer(v, dtype=np.uint8).astype(bool)
            cache["_union_keys"] = np.stack(np.unravel_index(np.flatnonzero(union), (S, S, S)), axis=1)
        keys = cache["_union_keys"]
        return float(sum(b.prob(keys).sum() for b in beliefs) / len(beliefs)) if keys.shape[0] else 0.0

    def plan(self, cancel: Callable[[], bool] | None = None) -> PlannedMove | PlannedFind:
        """Next action (PlannedMove or PlannedFind, with ``.stats``); PlannerNotSetError / SearchFinishedError."""
        if self.planner is None:
            raise PlannerNotSetError("no planner: call set_planner (CreatePlanner) first")
        if self.done:
            raise SearchFinishedError("every target is already found: nothing left to plan")
        self.prepare_planning()
        self._views_for = set()
        if getattr(self.planner, "uses_views", False):
            self.set_look_views(range(self.problem.num_nodes))
        self.problem.root_detected = self.last_detected & ~self.found_mask
        self.problem.root_node = self.robot_node
        self.problem.root_find_blocked = self._last_find_failed
        here = self.robot_view
        self.problem.root_still = frozenset(
            k for k, v in enumerate(self.problem.views[self.robot_node]) if here.rotation_to(v) < _STILL_RAD)
        self.problem.find_needs_detection = (self._planner_config or PlannerConfig()).find_needs_detection
        action = self.planner.plan(self, cancel)
        stats = dict(self.planner.last_stats)
        if action.is_find:
            ids, locs = self._find_targets()
            return PlannedFind(ids, locs, stats, action)
        return self._move(action, stats)

    def set_look_views(self, nodes: Iterable[int]) -> None:
        """Choose the look directions of graph ``nodes`` from the current belief (module doc) and
        install them in the SearchProblem (after ``prepare_planning``), with the blocks each view
        covers (``SearchProblem.set_views``' ``cover`` and ``block_totals``)."""
        p = self.problem
        k = (self._planner_config or PlannerConfig()).look_directions
        views, masses = list(p.views), list(p.masses)
        cover = list(p.cover) if p.cover is not None else [[None] * len(v) for v in p.views]
        grids = {j: self.beliefs[oid].prob_grid(0).ravel() for j, oid in enumerate(self._ids) if oid not in self._found}
        for n in nodes:
            views[n], masses[n], cover[n] = self._look_views(int(n), k, grids)
            self._views_for.add(int(n))
        p.set_views(views, masses, cover, self._block_totals(grids))

    def _block_totals(self, grids: dict) -> np.ndarray | None:
        """(blocks, objects) belief mass of each object in every block of ``_node_blocks`` (0 for found ones)."""
        if not grids:
            return None
        shift = self._block_shift(self._cam_models[min(grids)])
        S = self.region.octree_size
        s1, r = S >> shift, 1 << shift
        out = np.zeros((s1**3, len(self._ids)))
        for j, g in grids.items():
            out[:, j] = g.reshape(s1, r, s1, r, s1, r).sum(axis=(1, 3, 5)).ravel()
        return out

    def _move(self, action: MosAction, stats: dict) -> PlannedMove:
        n, k = action.node, action.look
        if n not in self._views_for:
            self.set_look_views([n])
        view = self.problem.views[n][k]
        pos = self.graph.positions_world[n]
        quat = Rotation.from_matrix(self.region.R @ view.matrix()).as_quat()
        pose = np.concatenate([pos, quat])
        cost = self.problem.move_cost(self.robot_node, self.robot_view, n, view)  # the model's own price
        return PlannedMove(int(n), pose, float(cost), stats, action)

    def _look_views(self, node: int, k: int, grids: dict) -> tuple[list[View], list[list[float]]]:
        """(views, masses[view][object], cover[view]) of ``node``: up to ``k`` look directions
        (module doc), the belief mass of each object each sees, and the blocks it covers (block
        ids, (blocks, objects) masses; None for a view seeing no mass); ``grids``: flat ground
        probabilities of the unfound objects by object index."""
        level = min(self.config.view_graph.score_level, self.region.max_level)
        unfound = [j for j, oid in enumerate(self._ids) if oid not in self._found]
        J = len(self._ids)
        origin = self.graph.positions_grid[node]
        if unfound:
            cam = self._cam_models[unfound[0]]
            flat, inv, rel, bids = self._node_blocks(node, cam)
            shift = self._block_shift(cam)
            s1 = self.region.octree_size >> shift
            bkeys = np.stack(np.unravel_index(bids, (s1, s1, s1)), axis=1) << shift
        if unfound and flat.size:
            Wb = np.zeros((J, rel.shape[0]))
            for j in unfound:
                Wb[j] = np.bincount(inv, weights=grids[j][flat], minlength=rel.shape[0])
            mass = Wb.sum(axis=0)
            nz = mass > 0
            if nz.any():
                Wb, mass, rel, bkeys, bids = Wb[:, nz], mass[nz], rel[nz], bkeys[nz], bids[nz]
                dirs = self._look_candidates(bkeys, mass, rel, level)
                picked = self._greedy_directions(rel, mass, dirs, cam, k, self._grid_up)
                if picked:
                    views = [View.toward(*map(float, d), self._grid_up) for d, _ in picked]
                    return (views,) + self._view_masses(node, views, cam, grids, unfound)
        best_k, best_p = None, -1.0
        for j in unfound:
            kk, pp = self.beliefs[self._ids[j]].top_k(1, level=level)
            if len(pp) and pp[0] > best_p:
                best_k, best_p = kk, float(pp[0])
        if best_k is None:
            return [self.robot_view], [[0.0] * J], [None]
        d = (best_k[0] + 0.5) * float(1 << level) - origin
        return [View.toward(*map(float, d), self._grid_up)], [[0.0] * J], [None]

    def _node_rel_cells(self, node: int) -> np.ndarray:
        """(V, 3) float32 centres of the cells visible from ``node`` relative to it (cached per SearchProblem)."""
        cache = self.problem.__dict__.setdefault("_node_rel", {})
        r = cache.get(node)
        if r is None:
            flat = self._node_keys(node)
            b = self.region.max_level
            keys = np.stack([flat >> (2 * b), (flat >> b) & ((1 << b) - 1), flat & ((1 << b) - 1)], axis=1)
            r = cache[node] = (keys + 0.5 - self.graph.positions_grid[node]).astype(np.float32)
        return r

    def _view_masses(self, node: int, views: list[View], cam: CameraModel, grids: dict,
                     unfound: list[int]) -> tuple[list[list[float]], list]:
        """Per view of ``node``: each object's belief mass in the visible cells inside its frustum
        (cell by cell, the cells an observation from there updates), and its cover (block ids,
        (blocks, objects) masses) for ``SearchProblem.set_views``."""
        flat, inv, _, bids = self._node_blocks(node, cam)
        rel = self._node_rel_cells(node)
        J, nb = len(self._ids), bids.size
        loc = rel @ np.concatenate([v.matrix() for v in views], axis=1).astype(np.float32)  # (V, 3 x views)
        w = np.zeros((J, flat.size))
        for j in unfound:
            w[j] = grids[j][flat]
        masses, cover = [], []
        for i in range(len(views)):
            x, y, z = loc[:, 3 * i], loc[:, 3 * i + 1], loc[:, 3 * i + 2]
            inside = (x >= cam.near) & (x <= cam.far) & (np.abs(y) <= x * cam.tan_h) & (np.abs(z) <= x * cam.tan_v)
            wb = np.stack([np.bincount(inv[inside], weights=w[j][inside], minlength=nb) for j in range(J)], axis=1)
            masses.append(wb.sum(axis=0).tolist())
            keep = wb.sum(axis=1) > 0
            cover.append((bids[keep], wb[keep]))
        return masses, cover

    @staticmethod
    def _look_candidates(keys: np.ndarray, w: np.ndarray, rel: np.ndarray, level: int) -> np.ndarray:
        """Candidate view directions (D, 3): toward the 24 coarse nodes with the most visible mass
        (their mass-weighted centres) and 26 fixed directions (axes, diagonals)."""
        ck = keys >> level
        s = int(ck.max()) + 1
        block = (ck[:, 0] * s + ck[:, 1]) * s + ck[:, 2]
        _, inv = np.unique(block, return_inverse=True)
        mass = np.bincount(inv, weights=w)
        centre = np.stack([np.bincount(inv, weights=w * rel[:, d]) for d in range(3)], axis=1) / mass[:, None]
        top = np.argsort(-mass, kind="stable")[:24]
        g = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)],
                     dtype=float)
        return np.vstack([centre[top], g])

    @staticmethod
    def _greedy_directions(rel: np.ndarray, w: np.ndarray, dirs: np.ndarray, cam: CameraModel,
                           k: int, up_dir=(0.0, 0.0, 1.0)) -> list[tuple[np.ndarray, np.ndarray]]:
        """Up to ``k`` (unit direction, inside (B,) bool) of ``dirs``, greedily: each the one whose
        frustum (``cam`` in cells, levelled like ``View.toward(*d, up_dir)``) holds the most of the
        mass ``w`` not yet covered."""
        n = np.linalg.norm(dirs, axis=1)
        f = dirs[n > 1e-9] / n[n > 1e-9, None]
        if f.shape[0] == 0:
            return []
        a = np.asarray(up_dir, dtype=float)
        left = np.cross(a, f)  # up x forward, as View.toward
        h = np.linalg.norm(left, axis=1)
        along = h <= 1e-9
        if along.any():  # looking along up: grid +y (else +x) made orthogonal to forward
            g = np.where(np.abs(f[along, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
            left[along] = g - (g * f[along]).sum(axis=1, keepdims=True) * f[along]
            h[along] = np.linalg.norm(left[along], axis=1)
        left /= h[:, None]
        up = np.cross(f, left)
        x = rel @ f.T  # (B, D)
        y = rel @ left.T
        z = rel @ up.T
        inside = (x >= cam.near) & (x <= cam.far) & (np.abs(y) <= x * cam.tan_h) & (np.abs(z) <= x * cam.tan_v)
        rem = w.astype(float).copy()
        out = []
        for _ in range(k):
            score = rem @ inside
            best = int(np.argmax(score))
            if score[best] <= 0:
                break
            out.append((f[best], inside[:, best]))
            rem[inside[:, best]] = 0.0
        return out

    def _find_targets(self) -> tuple[list[str], dict[str, np.ndarray]]:
        masses = {}
        best_cell = {}
        seen: dict[tuple, np.ndarray] = {}  # one ray cast per distinct (camera, occlusion)
        for oid in self._ids:
            if oid in self._found:
                continue
            view = (self.cameras[oid], self.occlusion[oid])
            if view not in seen:
                seen[view] = self.cameras[oid].visible_keys(
                    self.region, self.occupancy, self._pose, occlusion=view[1]
                )[0]
            vis = seen[view]
            labeled = self._last_labeled.get(oid)  # seen by the last detection, occluded or not
            if labeled is not None:
                S = self.region.octree_size
                flat = np.union1d((vis[:, 0] * S + vis[:, 1]) * S + vis[:, 2], labeled)
                vis = np.stack(np.unravel_index(flat, (S, S, S)), axis=1)
            if vis.shape[0] == 0:
                masses[oid] = 0.0
                continue
            p = self.beliefs[oid].prob(vis)
            masses[oid] = float(p.sum())
            best_cell[oid] = vis[int(np.argmax(p))]
        ids = [oid for oid, m in masses.items() if m >= 0.5]
        if not ids:
            ids = [max(masses, key=lambda o: (masses[o], -self._index[o]))]
        locs = {}
        for oid in ids:
            if oid in best_cell:
                locs[oid] = self.region.grid_to_world(best_cell[oid][None])[0]
            else:
                k, _ = self.beliefs[oid].top_k(1)
                locs[oid] = self.region.grid_to_world(k)[0]
        return ids, locs

    # --- observation ---------------------------------------------------------
    def update(
        self,
        camera_pose7,
        detections: Iterable[Detection] = (),
        objects_found: Sequence[str] = (),
        action: PlannedMove | PlannedFind | None = None,
    ) -> ObservationSummary:
        """Belief update from the camera at ``camera_pose7`` with ``detections`` (genmos.octree Detection).

        Objects in ``objects_found`` are marked found (their beliefs stop
        mattering); ``action`` (the executed planned action) and the detections
        are passed on to the planner. Raises InvalidPoseError, UnknownObjectError,
        InvalidInputError before changing anything.
        """
        pose = _check_pose(camera_pose7)
        dets, found_new = self._checked_observation(detections, objects_found)
        if action is not None and not isinstance(action, (PlannedMove, PlannedFind)):
            raise InvalidInputError(f"action must be a PlannedMove or PlannedFind, got {type(action).__name__}")
        unfound = [oid for oid in self._ids if oid not in self._found]
        cams = {oid: self.cameras[oid] for oid in unfound}
        obs = {}
        for flag in (True, False):  # one pass per occlusion setting
            group = {oid: c for oid, c in cams.items() if self.occlusion[oid] == flag}
            if group:
                obs.update(build_observations(self.region, self.occupancy, group, pose,
                                              [d for d in dets if d.label in group], occlusion=flag))
        self._see_proven(pose, obs)
        before = self._coarse(unfound)
        for oid, o in obs.items():
            a, b = self.likelihoods[oid]
            try:
                apply_observation(self.beliefs[oid], o, a, b)
            except InvalidInputError:
                # the update would zero the belief (a contradiction, e.g. beta = 0 and a missed
                # detection of a target believed in view): keep this object's belief as it was
                _log.warning("observation contradicts every location of %r (alpha %g, beta %g): "
                             "its belief is left unchanged", oid, a, b)
        prev_found = set(self._found)
        if isinstance(action, PlannedFind):
            self._learn_from_failed_find(action, set(found_new) | self._found)
        self._found.update(found_new)
        self._pose = pose
        detected = 0
        num_labeled = {}
        for oid in self._ids:
            o = obs.get(oid)
            num_labeled[oid] = 0 if o is None else o.num_labeled
            if o is not None and o.num_labeled and oid not in self._found:
                detected |= 1 << self._index[oid]
        self.last_detected = detected
        self.last_find_newly = len(self._found - prev_found)
        self._last_find_failed = isinstance(action, PlannedFind) and self.last_find_newly == 0
        size = self.region.octree_size
        self._last_labeled = {}
        for oid, o in obs.items():
            if o.num_labeled:
                k = o.keys[o.labeled]
                self._last_labeled[oid] = (k[:, 0] * size + k[:, 1]) * size + k[:, 2]
        labeled = [f for oid, f in self._last_labeled.items() if oid not in self._found]
        if labeled:
            self._prove_visible(np.unique(np.concatenate(labeled)))
        if obs:
            # union of the objects' visible voxels, unique on flat indices (np.unique axis=0 is ~20x slower)
            size = self.region.octree_size
            flat = np.unique(np.concatenate([(o.keys[:, 0] * size + o.keys[:, 1]) * size + o.keys[:, 2]
                                             for o in obs.values()]))
            keys = np.stack([flat // (size * size), (flat // size) % size, flat % size], axis=1)
        else:
            keys = np.zeros((0, 3), dtype=np.int64)
        visible_world = self.region.grid_to_world(keys) if keys.shape[0] else np.zeros((0, 3))
        if self.planner is not None:
            changed = self._found != prev_found or self._tv(before, self._coarse(unfound)) > _TV_RESET
            if changed or action is None or action.action is None or self.problem is None:
                self.planner.reset()
            else:
                self.planner.update(self, action.action, self.problem.observation(detected))
        return ObservationSummary(visible_world, int(keys.shape[0]), num_labeled)

    def _learn_from_failed_find(self, action: PlannedFind, confirmed: set) -> None:
        """A declared target that the robot did not confirm is not at the declared location: its
        belief within the object's half size + one cell of that location is multiplied by
        ``_FAILED_FIND_FACTOR`` (the Find's verdict is an observation; without this a label-only
        detector's repeated Finds at the same most-probable cell never learn)."""
        sizes = {o.id: o.size for o in self.config.objects}
        for oid in action.object_ids:
            loc = action.locations_world.get(oid)
            if oid in confirmed or oid not in self._index or loc is None:
                continue
            size = np.broadcast_to(np.asarray(sizes[oid], dtype=float), (3,))
            half = size / 2.0 + self.region.res
            S = self.region.octree_size
            lo = np.floor(self.region.world_to_grid_coords((np.asarray(loc) - half)[None])[0]).astype(int)
            hi = np.floor(self.region.world_to_grid_coords((np.asarray(loc) + half)[None])[0]).astype(int)
            lo, hi = np.clip(np.minimum(lo, hi), 0, S - 1), np.clip(np.maximum(lo, hi), 0, S - 1)
            axes = [np.arange(a, b + 1) for a, b in zip(lo, hi)]
            keys = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            try:
                self.beliefs[oid].update(keys, _FAILED_FIND_FACTOR)
            except InvalidInputError:  # every bit of belief was there: keep it
                _log.warning("a failed Find of %r covered all of its belief: left unchanged", oid)

    def _coarse(self, ids: list[str]) -> list[np.ndarray]:
        level = min(_RESET_LEVEL, self.region.max_level)
        return [self.beliefs[oid].prob_grid(level) for oid in ids]

    @staticmethod
    def _tv(a: list[np.ndarray], b: list[np.ndarray]) -> float:
        if not a:
            return 0.0
        return max(0.5 * float(np.abs(x - y).sum()) for x, y in zip(a, b))

    # --- reports -------------------------------------------------------------
    def object_beliefs(
        self, object_ids: Sequence[str] | None = None, top_k: int | None = None,
        threshold: float | None = None, level: int = 0,
    ) -> dict[str, BeliefVoxels]:
        """Belief voxels per object: the ``top_k`` most probable, or those >= ``threshold``, else all nonzero."""
        ids = self._ids if object_ids is None else list(object_ids)
        for oid in ids:
            if oid not in self._index:
                raise UnknownObjectError(f"unknown object id {oid!r}; searched objects: {self._ids}")
        if not isinstance(level, (int, np.integer)) or not (0 <= level <= self.region.max_level):
            raise InvalidInputError(f"level must be an integer in 0..{self.region.max_level}, got {level}")
        if top_k is not None and (not isinstance(top_k, (int, np.integer)) or top_k < 0):
            raise InvalidInputError(f"top_k must be an integer >= 0, got {top_k}")
        if threshold is not None and not (np.isfinite(threshold) and 0 <= threshold <= 1):
            raise InvalidInputError(f"threshold must be in [0, 1], got {threshold}")
        out = {}
        for oid in ids:
            b = self.beliefs[oid]
            if top_k is not None:
                keys, probs = b.top_k(int(top_k), level=level)
            else:
                keys, probs = b.above(0.0 if threshold is None else float(threshold), level=level)
            centers = self.region.grid_to_world(keys, level=level) if len(keys) else np.zeros((0, 3))
            out[oid] = BeliefVoxels(centers, self.region.res * (1 << level), probs)
        return out

    def robot_state(self) -> RobotState:
        g = self.graph
        return RobotState(self._pose.copy(), self.found, g.positions_world.copy(), g.edges.copy())
