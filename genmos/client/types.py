"""Plain result and input types of the client SDK (world frame, meters, quaternions x, y, z, w)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_ORDER_HINT = (
    "GenMOS poses are (position (x, y, z) m, orientation quaternion (x, y, z, w)); "
    "convert a (w, x, y, z) quaternion with genmos.client.geometry.quat_wxyz_to_xyzw and yaw/pitch "
    "angles with quat_from_yaw_pitch"
)


def _numbers(v, n: int, what: str) -> tuple[float, ...]:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be {n} numbers, got {v!r}; {_ORDER_HINT}") from None
    if a.shape != (n,):
        extra = ""
        if what.startswith("orientation") and a.shape == (3,):
            extra = " (Euler angles? use quat_from_yaw_pitch)"
        raise ValueError(f"{what} must be {n} numbers, got {a.size}: {a.tolist()}{extra}; {_ORDER_HINT}")
    return tuple(float(x) for x in a)


def _xyz_of(o, keys: str):
    """Fields ``keys`` of a mapping or attribute object (ROS geometry_msgs style), else None."""
    if isinstance(o, dict):
        return [o[k] for k in keys] if all(k in o for k in keys) else None
    return [getattr(o, k) for k in keys] if all(hasattr(o, k) for k in keys) else None


@dataclass(frozen=True)
class Pose:
    """A world-frame pose: ``position`` (x, y, z) m, ``orientation`` unit quaternion (x, y, z, w).

    Fields are stored as float tuples; a wrong count raises ValueError naming the expected order.
    ``Pose((position, quaternion))`` takes a ROS-style pair; :meth:`of` also takes 7 numbers or a
    ROS-style message.
    """

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        pos = self.position
        if isinstance(pos, (tuple, list)) and len(pos) == 2 and all(np.ndim(v) == 1 for v in pos):
            if (np.size(pos[0]), np.size(pos[1])) == (3, 4):  # Pose((position, quaternion)), ROS style
                if tuple(self.orientation) != (0.0, 0.0, 0.0, 1.0):
                    raise ValueError("give a (position, quaternion) pair or position and orientation, not both")
                object.__setattr__(self, "orientation", pos[1])
                pos = pos[0]
            elif (np.size(pos[0]), np.size(pos[1])) == (4, 3):
                raise ValueError(f"got a (4 numbers, 3 numbers) pair: (quaternion, position)? Pass (position, "
                                 f"quaternion); {_ORDER_HINT}")
        object.__setattr__(self, "position", _numbers(pos, 3, "position (x, y, z)"))
        object.__setattr__(self, "orientation", _numbers(self.orientation, 4, "orientation (x, y, z, w)"))

    @classmethod
    def of(cls, value) -> Pose:
        """A Pose from a Pose, a ``(position, quaternion)`` pair (ROS style: 3 then 4 numbers,
        quaternion (x, y, z, w)), 7 numbers ``[x, y, z, qx, qy, qz, qw]``, or a mapping / object
        with ``position`` (x, y, z) and ``orientation`` (x, y, z, w) fields (geometry_msgs/Pose).
        Anything else raises ValueError saying which order is expected."""
        if isinstance(value, Pose):
            return value
        pos = value.get("position") if isinstance(value, dict) else getattr(value, "position", None)
        ori = value.get("orientation") if isinstance(value, dict) else getattr(value, "orientation", None)
        if pos is not None and ori is not None:
            p = _xyz_of(pos, "xyz")
            q = _xyz_of(ori, "xyzw")
            return cls(pos if p is None else p, ori if q is None else q)
        if isinstance(value, (tuple, list)) and len(value) == 2:
            a, b = value
            la, lb = np.size(a), np.size(b)
            if (la, lb) == (4, 3):
                raise ValueError(
                    f"got a (4 numbers, 3 numbers) pair: (quaternion, position)? Pass (position, quaternion); "
                    f"{_ORDER_HINT}"
                )
            return cls(a, b)
        try:
            a = np.asarray(value, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"cannot read a pose from {value!r}; {_ORDER_HINT}") from None
        if a.shape != (7,):
            raise ValueError(
                f"a pose is a Pose, a (position, quaternion) pair or 7 numbers [x, y, z, qx, qy, qz, qw], "
                f"got {a.size} numbers; {_ORDER_HINT}"
            )
        return cls(a[:3], a[3:])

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
    warnings: tuple[str, ...] = field(default=(), compare=False)  # PlanAction's "<code>: <message>"s
    global_place: bool = False  # hierarchical search: a move of the global level to a place


@dataclass(frozen=True)
class Stay:
    """Planned action (hierarchical search): search locally here. The robot does not move; it sends
    the cloud of the local region (``region_center``, ``region_size``, world m) and observes."""

    action_id: str
    region_center: tuple[float, float, float]
    region_size: tuple[float, float, float]
    stats: dict = field(default_factory=dict, compare=False)
    warnings: tuple[str, ...] = field(default=(), compare=False)


@dataclass(frozen=True)
class Find:
    """Planned action: declare ``object_ids`` found; ``locations`` is where the agent believes each is."""

    action_id: str
    object_ids: tuple[str, ...]
    locations: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    stats: dict = field(default_factory=dict, compare=False)  # num_sims, planning_time_s, max_depth
    warnings: tuple[str, ...] = field(default=(), compare=False)  # PlanAction's "<code>: <message>"s


Action = MoveViewpoint | Find | Stay


@dataclass(frozen=True)
class Observation:
    """What the robot perceives after an action: detections and, optionally, a fresh local cloud."""

    detections: tuple[Detection, ...] = ()
    cloud: np.ndarray | None = None  # (N, 3) float32 world-frame points, or None


# --- results of the query / observation RPCs -------------------------------------------------


@dataclass(frozen=True)
class RegionUpdate:
    """UpdateSearchRegion's answer: lifecycle ``state`` name, whether it built the agent, points
    accepted (``num_points``) and inside the search region (``num_points_inside``), and the
    server's ``warnings`` ("<code>: <message>", docs/robot-adapter.md)."""

    state: str
    created: bool
    num_points: int
    num_points_inside: int = 0
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ObservationResult:
    """ProcessObservation's answer: visible voxel count, labeled voxels per object, found ids, done flag.

    ``fov_voxels`` is the (V, 3) float32 world-frame centers of the visible FOV
    voxels (edge ``fov_edge_m``) when asked for, else None. ``warnings``: the server's
    "<code>: <message>" strings (e.g. a detection outside the frustum, docs/robot-adapter.md).
    """

    found: tuple[str, ...]
    done: bool
    num_visible: int = 0
    num_labeled: dict[str, int] = field(default_factory=dict)
    fov_voxels: np.ndarray | None = None
    fov_edge_m: float = 0.0
    warnings: tuple[str, ...] = ()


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
    region_center: tuple[float, float, float] | None = None  # a requested local region (hierarchical stay)
    region_size: tuple[float, float, float] | None = None
