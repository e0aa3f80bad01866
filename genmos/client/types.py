"""Plain result and input types of the client SDK (world frame, meters, quaternions x, y, z, w)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Pose:
    """A world-frame pose: ``position`` (x, y, z) m, ``orientation`` quaternion (x, y, z, w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def as_array(self) -> np.ndarray:
        """(7,) float64 array [x, y, z, qx, qy, qz, qw]."""
        return np.array([*self.position, *self.orientation], dtype=np.float64)


@dataclass(frozen=True)
class Box3D:
    """An oriented box: ``center`` pose (world) and ``size`` (x, y, z) edge lengths in m."""

    center: Pose
    size: tuple[float, float, float]


@dataclass(frozen=True)
class Detection:
    """One detection: ``label`` (object id), ``score`` in [0, 1], ``box`` or None for label-only."""

    label: str
    score: float = 1.0
    box: Box3D | None = None


@dataclass(frozen=True)
class MoveViewpoint:
    """Planned action: move the camera to ``goal`` (world frame) at view graph node ``node_id``."""

    action_id: str
    goal: Pose
    node_id: int
    expected_cost: float
    stats: dict = field(default_factory=dict, compare=False)  # num_sims, planning_time_s, max_depth


@dataclass(frozen=True)
class Find:
    """Planned action: declare ``object_ids`` found; ``locations`` is where the agent believes each is."""

    action_id: str
    object_ids: tuple[str, ...]
    locations: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    stats: dict = field(default_factory=dict, compare=False)  # num_sims, planning_time_s, max_depth


Action = MoveViewpoint | Find


@dataclass(frozen=True)
class Observation:
    """What the robot perceives after an action: detections and, optionally, a fresh local cloud."""

    detections: tuple[Detection, ...] = ()
    cloud: np.ndarray | None = None  # (N, 3) float32 world-frame points, or None


# --- results of the query / observation RPCs -------------------------------------------------


@dataclass(frozen=True)
class RegionUpdate:
    """UpdateSearchRegion's answer: lifecycle ``state`` name, whether it built the agent, points accepted."""

    state: str
    created: bool
    num_points: int


@dataclass(frozen=True)
class ObservationResult:
    """ProcessObservation's answer: visible voxel count, labeled voxels per object, found ids, done flag.

    ``fov_voxels`` is the (V, 3) float32 world-frame centers of the visible FOV
    voxels (edge ``fov_edge_m``) when asked for, else None.
    """

    found: tuple[str, ...]
    done: bool
    num_visible: int = 0
    num_labeled: dict[str, int] = field(default_factory=dict)
    fov_voxels: np.ndarray | None = None
    fov_edge_m: float = 0.0


@dataclass(frozen=True)
class ObjectBelief:
    """Belief of one object: ``centers`` (N, 3) world m, cubes of edge ``edge_m``, ``probs`` (N,) non-increasing."""

    object_id: str
    centers: np.ndarray
    edge_m: float
    probs: np.ndarray
    found: bool = False


@dataclass(frozen=True)
class RobotBelief:
    """The agent's robot state: camera pose, found ids, lifecycle ``state`` name, view graph (world m)."""

    camera_pose: Pose
    found: tuple[str, ...]
    state: str
    action_in_flight: str
    graph_nodes: np.ndarray  # (K, 3) float32
    graph_edges: np.ndarray  # (E, 2) int32 node ids


@dataclass(frozen=True)
class ServerEvent:
    """A ListenServer message. ``type``: "status" | "request_update_search_region" | "agent_deleted"."""

    type: str
    state: str  # lifecycle state name, e.g. "ready", "action_in_flight"
    message: str
    time_s: float  # POSIX seconds
