"""Vision-service detections (2D boxes with ``class_name`` and ``confidence``) -> label-only detections.

The thesis ran an MS-COCO detector on the UR5e's gripper camera and kept only the event
"object seen" (no depth, so no 3D box): each accepted class becomes a label-only
:class:`~genmos.client.types.Detection` of the mapped object id, the best confidence per id.
Classes not mapped to a target are ignored with a warning (once per class name).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping

from genmos.client.types import Detection

log = logging.getLogger("genmos_clients.ur5e")


class LabelMapper:
    """Maps vision class names to target ids. ``labels`` {class_name: object_id}; empty: the
    class name is the object id. Only ids in ``targets`` (the agent config's objects) pass."""

    def __init__(self, labels: Mapping[str, str], targets: Iterable[str], min_confidence: float):
        self.labels = dict(labels)
        self.targets = set(targets)
        self.min_confidence = float(min_confidence)
        self._warned: set[str] = set()
        bad = sorted(set(self.labels.values()) - self.targets) if self.targets else []
        if bad:
            raise ValueError(f"ur5e.detector.labels maps to {bad}, which are not objects of the agent config "
                             f"({sorted(self.targets)})")

    def detections(self, boxes: Iterable) -> tuple[Detection, ...]:
        """``boxes``: objects with ``class_name`` and ``confidence`` (viam.proto.service.vision.Detection)."""
        best: dict[str, float] = {}
        for b in boxes:
            name = str(b.class_name)
            oid = self.labels.get(name, name if not self.labels else None)
            if oid is None or (self.targets and oid not in self.targets):
                if name not in self._warned:
                    self._warned.add(name)
                    log.warning("vision class %r is not a search target (known: %s); ignored", name,
                                sorted(self.labels) if self.labels else sorted(self.targets))
                continue
            conf = float(b.confidence)
            if conf >= self.min_confidence and conf > best.get(oid, -1.0):
                best[oid] = conf
        return tuple(Detection(oid, min(max(c, 0.0), 1.0), None) for oid, c in sorted(best.items()))
