"""Configs and a small fake robot (box world) that speaks the Robot protocol."""

from __future__ import annotations

import numpy as np

from genmos.client.types import Box3D, Detection, Find, MoveViewpoint, Observation, Pose

ONE_CUP_YAML = """
search_region: {octree_size: 16, res: 0.2, region_size: [3.2, 3.2, 1.6], center: [0.0, 0.0, 0.8]}
objects: [{id: cup, size: 0.2}]
detectors:
  cup: {fov_deg: 60, near: 0.2, far: 2.0, true_positive: 0.95, false_positive: 0.01}
view_graph: {num_nodes: 6, sep: 0.4, num_candidates: 100}
planner: {type: pouct, num_sims: 40, max_depth: 4}
seed: 1
"""
TWO_YAML = ONE_CUP_YAML.replace(
    "objects: [{id: cup, size: 0.2}]", "objects: [{id: cup, size: 0.2}, {id: book, size: 0.2}]"
).replace(
    "  cup: {fov_deg", "  book: {fov_deg: 60, near: 0.2, far: 2.0, true_positive: 0.95, false_positive: 0.01}\n  cup: {fov_deg"
)


def quat_to_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class BoxWorldRobot:
    """A robot in a world of a floor and one table, with targets at fixed positions.

    Its camera looks along its +x axis (60 deg square frustum, 0.2-2.0 m); it sees a
    target whose center is inside the frustum and reports a 0.2 m box there. Moves
    are instantaneous; ``fail_moves_after`` makes every later move fail.
    """

    def __init__(self, targets: dict[str, tuple], start: Pose | None = None, fail_moves_after=None):
        start = start or Pose((-1.2, -1.2, 1.0))
        self.targets = {k: np.asarray(v, dtype=float) for k, v in targets.items()}
        self.pose = start
        self.fail_moves_after = fail_moves_after
        self.moves: list[MoveViewpoint] = []
        self.finds: list[Find] = []
        self.stopped = 0
        rng = np.random.default_rng(0)
        self.cloud = np.concatenate(
            [
                rng.uniform([-1.6, -1.6, 0.0], [1.6, 1.6, 0.02], size=(2000, 3)),
                rng.uniform([0.4, -0.6, 0.0], [1.0, 0.2, 0.6], size=(1000, 3)),
            ]
        ).astype(np.float32)

    def visible(self) -> list[str]:
        R = quat_to_matrix(self.pose.orientation)
        out = []
        half = np.tan(np.radians(30))
        for oid, p in self.targets.items():
            local = R.T @ (p - np.array(self.pose.position))
            depth = local[0]
            if 0.2 <= depth <= 2.0 and abs(local[1]) <= depth * half and abs(local[2]) <= depth * half:
                out.append(oid)
        return out

    # --- Robot protocol ---------------------------------------------------------------
    def camera_pose(self) -> Pose:
        return self.pose

    def region_cloud(self) -> np.ndarray:
        return self.cloud

    def observe(self) -> Observation:
        dets = tuple(
            Detection(oid, 0.9, Box3D(Pose(tuple(self.targets[oid])), (0.2, 0.2, 0.2))) for oid in self.visible()
        )
        return Observation(detections=dets)

    def move_to(self, action: MoveViewpoint) -> bool:
        self.moves.append(action)
        if self.fail_moves_after is not None and len(self.moves) > self.fail_moves_after:
            return False
        self.pose = action.goal
        return True

    def signal_find(self, action: Find) -> list[str]:
        self.finds.append(action)
        seen = set(self.visible())
        return [oid for oid in action.object_ids if oid in seen]

    def stop(self) -> None:
        self.stopped += 1
