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


@dataclass(frozen=True)
class Find:
    """Planned action: declare ``object_ids`` found; ``locations`` is where the agent believes each is."""

    action_id: str
    object_ids: tuple[str, ...]
    locations: dict[str, tuple[float, float, float]] = field(default_factory=dict)


Action = MoveViewpoint | Find


@dataclass(frozen=True)
class Observation:
    """What the robot perceives after an action: detections and, optionally, a fresh local cloud."""

    detections: tuple[Detection, ...] = ()
    cloud: np.ndarray | None = None  # (N, 3) float32 world-frame points, or None
