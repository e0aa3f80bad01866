"""``vision_msgs/Detection3DArray`` dicts (ROS 1 noetic layout) -> world-frame GenMOS detections.

Noetic's vision_msgs (0.0.x): ``Detection3D{header, results[], bbox, source_cloud}``,
``ObjectHypothesisWithPose{int64 id, float64 score, PoseWithCovariance pose}``,
``BoundingBox3D{Pose center, Vector3 size}``. The class ``id`` is numeric; the
``detection_labels`` setting maps it to a GenMOS object id (an unmapped id is used as its
string). The later layout ``results[].hypothesis{class_id, score}`` is read too. Each box
is in its detection's ``header.frame_id`` (the array's when empty) and is moved to the world
frame through TF; a detection in a frame TF does not connect is dropped with a warning.
"""

from __future__ import annotations

import logging

import numpy as np

from genmos.client.types import Box3D, Detection

from .tf import TFBuffer, TransformError, matrix_to_pose, pose_msg_to_matrix, strip_frame

log = logging.getLogger("genmos_clients.movo")


def best_hypothesis(det: dict) -> tuple[str, float] | None:
    """(class id as a string, score) of the highest-scoring result, or None without results."""
    best = None
    for r in det.get("results") or []:
        if "hypothesis" in r:  # vision_msgs >= 3 (ROS 2 layout)
            cid, score = r["hypothesis"].get("class_id"), r["hypothesis"].get("score", 0.0)
        else:
            cid, score = r.get("id"), r.get("score", 0.0)
        if cid is None:
            continue
        if best is None or float(score) > best[1]:
            best = (str(cid), float(score))
    return best


def to_world(msg: dict, tf: TFBuffer, world_frame: str, labels: dict[str, str],
             min_score: float = 0.0, warned: set | None = None) -> tuple[Detection, ...]:
    """Detections of one Detection3DArray dict in ``world_frame``; unknown frames dropped with a warning."""
    array_frame = strip_frame((msg.get("header") or {}).get("frame_id", ""))
    out = []
    for det in msg.get("detections") or []:
        hyp = best_hypothesis(det)
        if hyp is None:
            log.warning("dropping a detection with no results (no class id)")
            continue
        cid, score = hyp
        if score < min_score:
            continue
        label = labels.get(cid, cid)
        frame = strip_frame((det.get("header") or {}).get("frame_id", "")) or array_frame
        try:
            world_tform_frame = tf.lookup(world_frame, frame)
        except TransformError as e:
            key = (label, frame)
            if warned is None or key not in warned:
                log.warning("dropping detection %r in frame %r: no transform to %r (%s)",
                            label, frame or "<empty>", world_frame, e)
                if warned is not None:
                    warned.add(key)
            continue
        bbox = det.get("bbox") or {}
        center = matrix_to_pose(world_tform_frame @ pose_msg_to_matrix(bbox["center"]))
        size = tuple(float(abs(bbox["size"][k])) for k in "xyz")
        if not all(np.isfinite(center.position)) or min(size) <= 0:
            log.warning("dropping detection %r with a degenerate box (size %s)", label, size)
            continue
        out.append(Detection(label, float(np.clip(score, 0.0, 1.0)), Box3D(center, size)))
    return tuple(out)
