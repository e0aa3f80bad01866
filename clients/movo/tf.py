"""A TF buffer fed by ``tf2_msgs/TFMessage`` dicts (``/tf``, ``/tf_static``) as rosbridge sends them.

Keeps the latest transform ``parent_tform_child`` per child frame (a TF tree:
one parent each) as 4x4 matrices; a lookup composes the chain between two
frames through their common ancestor. No time interpolation: the latest
transform of each edge is used (the robot stands still while it observes).
Frame names are compared without a leading ``/`` (tf1 style).
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from genmos.client.geometry import matrix_to_quat, quat_to_matrix
from genmos.client.types import Pose

log = logging.getLogger("genmos_clients.movo")


class TransformError(LookupError):
    """No chain of transforms connects the two frames (yet)."""


def strip_frame(name: str) -> str:
    return str(name).lstrip("/")


def transforms_to_matrices(transforms: list[dict]) -> np.ndarray:
    """geometry_msgs/Transform dicts -> (N, 4, 4) homogeneous matrices; ValueError on a non-unit rotation."""
    t = np.array([[tr["translation"][k] for k in "xyz"] for tr in transforms], dtype=np.float64).reshape(-1, 3)
    m = np.zeros((len(transforms), 4, 4))
    m[:, :3, :3] = [quat_to_matrix([tr["rotation"][k] for k in "xyzw"]) for tr in transforms]
    m[:, :3, 3] = t
    m[:, 3, 3] = 1.0
    return m


def pose_msg_to_matrix(pose: dict) -> np.ndarray:
    """geometry_msgs/Pose dict -> 4x4 matrix."""
    return transforms_to_matrices([{"translation": pose["position"], "rotation": pose["orientation"]}])[0]


def matrix_to_pose(m: np.ndarray) -> Pose:
    return Pose(tuple(float(v) for v in m[:3, 3]), matrix_to_quat(m[:3, :3]))


def transform_points(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply the 4x4 ``a_tform_b`` to (N, 3) points in frame b -> (N, 3) in frame a."""
    return points @ m[:3, :3].T + m[:3, 3]


class TFBuffer:
    """Thread-safe latest-transform store; ``lookup(target, source)`` gives ``target_tform_source``."""

    def __init__(self):
        self._lock = threading.Lock()
        self._edges: dict[str, tuple[str, np.ndarray]] = {}  # child -> (parent, parent_tform_child)
        self._updates = 0
        self._cond = threading.Condition(self._lock)

    @property
    def updates(self) -> int:
        """Number of TFMessages ingested so far."""
        return self._updates

    def ingest(self, message: dict) -> None:
        """Add a tf2_msgs/TFMessage dict; a message with a malformed transform is skipped whole, with a warning."""
        items = message.get("transforms") or []
        if not items:
            return
        try:
            mats = transforms_to_matrices([it["transform"] for it in items])
        except (KeyError, TypeError, ValueError) as e:
            log.warning("skipping a TFMessage (%s): %s", ", ".join(str(it.get("child_frame_id")) for it in items), e)
            return
        with self._cond:
            for it, m in zip(items, mats):
                child = strip_frame(it["child_frame_id"])
                self._edges[child] = (strip_frame(it["header"]["frame_id"]), m)
            self._updates += 1
            self._cond.notify_all()

    def wait_for_update(self, after: int, timeout: float) -> bool:
        """Block until more than ``after`` messages have been ingested; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._updates <= after:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def _chain(self, frame: str) -> list[str]:
        """Frames from ``frame`` up to its root (cycle-safe)."""
        out = [frame]
        while out[-1] in self._edges and len(out) <= len(self._edges) + 1:
            out.append(self._edges[out[-1]][0])
        return out

    def lookup(self, target: str, source: str) -> np.ndarray:
        """4x4 ``target_tform_source``; raises TransformError naming the missing link."""
        target, source = strip_frame(target), strip_frame(source)
        with self._lock:
            up_s, up_t = self._chain(source), self._chain(target)
            common = next((f for f in up_s if f in set(up_t)), None)
            if common is None:
                known = "none" if not self._edges else ", ".join(sorted(set(self._edges) | {p for p, _ in self._edges.values()}))
                raise TransformError(
                    f"no TF chain from {target!r} to {source!r}: {source!r} reaches root {up_s[-1]!r}, "
                    f"{target!r} reaches root {up_t[-1]!r} (known frames: {known})")
            # common_tform_source = product of parent_tform_child from common down to source
            down_s = [self._edges[f][1] for f in up_s[: up_s.index(common)]][::-1]
            down_t = [self._edges[f][1] for f in up_t[: up_t.index(common)]][::-1]
        common_tform_source = _compose(down_s)
        common_tform_target = _compose(down_t)
        return np.linalg.inv(common_tform_target) @ common_tform_source

    def can_transform(self, target: str, source: str) -> bool:
        try:
            self.lookup(target, source)
            return True
        except TransformError:
            return False


def _compose(mats: list[np.ndarray]) -> np.ndarray:
    if not mats:
        return np.eye(4)
    if len(mats) == 1:
        return mats[0]
    return np.linalg.multi_dot(mats)
