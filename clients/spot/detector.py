"""Object detection on Spot: a ``Detector`` interface and the network compute bridge detector.

A detector looks at the gripper camera's color and depth images and returns
2D detections (a box in pixels of an image, with that image's transform
snapshot). :func:`lift_detection` turns each into a GenMOS detection: a 3D
box from the depth pixels inside the 2D box (median depth, robust
percentile extents, as the thesis projected its YOLOv5 boxes), or label-only
when depth is missing. A detection whose image frame the snapshot does not
know raises :class:`~clients.spot.frames.FrameError` (the robot drops it with a warning).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from bosdyn.api import image_pb2
from bosdyn.api import network_compute_bridge_pb2 as ncb_pb2
from google.protobuf import wrappers_pb2

from genmos.client.types import Box3D, Detection, Pose

from .cloud import Intrinsics, backproject, decode_depth
from .frames import FrameError, snapshot_tform, transform_points
from .settings import DetectorSettings

log = logging.getLogger("genmos_clients.spot.detector")


@dataclass(frozen=True)
class Detection2D:
    """A 2D detection: ``label`` (the model's), ``score``, ``box`` (u0, v0, u1, v1) in pixels of
    ``image`` (an ImageResponse: intrinsics, size; None = the depth image's own pixel grid),
    expressed in ``frame_name`` of ``snapshot``."""

    label: str
    score: float
    box: tuple[float, float, float, float]
    image: object
    frame_name: str
    snapshot: object


@runtime_checkable
class Detector(Protocol):
    def detect(self, color, depth) -> list[Detection2D]:
        """2D detections given the hand ``color`` and ``depth`` ImageResponses (either may be None)."""
        ...


class NoDetector:
    """Detects nothing (``detector.type: none``): the search runs on occupancy and negatives only."""

    def detect(self, color, depth) -> list[Detection2D]:
        return []


class NetworkComputeBridgeDetector:
    """Runs a model on the robot's network compute bridge (``NetworkComputeBridgeClient``).

    The bridge captures the image itself from the color source (its API takes image
    source names, not pixels); the robot stands still while it observes, so the box applies
    to the depth image captured just before. Each ``WorldObject`` in the answer gives a
    polygon (its bounding box is used), a label (``name``; the text after ``_label_`` when
    present, the convention of the SDK's example workers) and a confidence
    (``additional_properties`` packing a ``FloatValue``; 1.0 when absent).
    """

    def __init__(self, client, settings: DetectorSettings, color_source: str, timeout: float):
        self.client = client
        self.settings = settings
        self.color_source = color_source
        self.timeout = timeout

    def request(self) -> ncb_pb2.NetworkComputeRequest:
        src = ncb_pb2.ImageSourceAndService(image_source=self.color_source)
        return ncb_pb2.NetworkComputeRequest(
            input_data_bridge=ncb_pb2.NetworkComputeInputDataBridge(
                image_sources_and_services=[src],
                parameters=ncb_pb2.ComputeParameters(model_name=self.settings.model)),
            server_config=ncb_pb2.NetworkComputeServerConfiguration(service_name=self.settings.service))

    def detect(self, color, depth) -> list[Detection2D]:
        resp = self.client.network_compute_bridge_command(self.request(), timeout=self.timeout)
        captured = _captured_image(resp)
        out: list[Detection2D] = []
        for key, output in resp.output_images.items():
            image = output.image_response if output.image_response.shot.frame_name_image_sensor else captured
            for obj in output.object_in_image:
                det = _from_world_object(obj, image, key, fallback=depth)
                if det is not None and det.score >= self.settings.min_confidence:
                    out.append(det)
        return out


def _captured_image(resp):
    """The image the bridge captured (``image_responses``) as an ImageResponse, or None."""
    for cap in resp.image_responses:
        if cap.shot.frame_name_image_sensor:
            return image_pb2.ImageResponse(shot=cap.shot, source=cap.source)
    return None


def _from_world_object(obj, image, key: str, fallback=None) -> Detection2D | None:
    """A WorldObject's box in ``image`` (None: the bridge returned no image; then the object's own
    frame, else the registered depth image ``fallback``, gives frame and snapshot)."""
    verts = obj.image_properties.coordinates.vertexes
    if not verts:
        log.warning("network compute output %r: object %r has no image coordinates; ignored", key, obj.name)
        return None
    us = [p.x for p in verts]
    vs = [p.y for p in verts]
    label = obj.name.split("_label_")[-1] if "_label_" in obj.name else obj.name
    score = 1.0
    if obj.HasField("additional_properties") and obj.additional_properties.Is(wrappers_pb2.FloatValue.DESCRIPTOR):
        conf = wrappers_pb2.FloatValue()
        obj.additional_properties.Unpack(conf)
        score = float(conf.value)
    source = image if image is not None else fallback
    frame = obj.image_properties.frame_name_image_coordinates or (
        source.shot.frame_name_image_sensor if source is not None else "")
    snapshot = obj.transforms_snapshot if obj.transforms_snapshot.child_to_parent_edge_map else (
        source.shot.transforms_snapshot if source is not None else None)
    return Detection2D(label, score, (min(us), min(vs), max(us), max(vs)), image, frame, snapshot)


def lift_detection(det: Detection2D, object_id: str, depth, world_frame: str,
                   settings: DetectorSettings) -> Detection:
    """GenMOS detection of ``object_id``: a world-frame 3D box from the ``depth`` ImageResponse
    pixels inside ``det.box``, or label-only when there is no usable depth.

    Raises FrameError when ``det.frame_name`` is not in its snapshot (the detection cannot be
    placed). Depth is used only when it shares the detection's optical frame (e.g.
    ``hand_depth_in_hand_color_frame`` for ``hand_color_image``); the box is mapped to depth
    pixels through both images' intrinsics. Points within ``depth_band_m`` of the median depth
    are kept; the box spans their ``box_percentiles`` in world x, y, z (at least ``min_box_size_m``).
    """
    if det.snapshot is None:
        raise FrameError(f"the detection gives no transform snapshot to place frame {det.frame_name!r}")
    world_tform_det = snapshot_tform(det.snapshot, world_frame, det.frame_name)  # FrameError if unknown
    score = float(np.clip(det.score, 0.0, 1.0))
    if depth is None:
        return Detection(object_id, score)
    if depth.shot.frame_name_image_sensor != det.frame_name:
        log.debug("depth frame %s differs from detection frame %s: label-only",
                  depth.shot.frame_name_image_sensor, det.frame_name)
        return Detection(object_id, score)
    pts = box_points(det, depth, settings)
    if len(pts) < settings.min_depth_pixels:
        return Detection(object_id, score)
    world = transform_points(world_tform_det, pts)
    return Detection(object_id, score, robust_box(world, settings))


def box_points(det: Detection2D, depth, settings: DetectorSettings) -> np.ndarray:
    """(N, 3) optical-frame points of the depth pixels inside ``det.box``, near the object's median depth."""
    kd = Intrinsics.from_image(depth)
    kc = Intrinsics.from_image(det.image) if det.image is not None and det.image.source.HasField("pinhole") else kd
    u0, v0, u1, v1 = det.box
    (du0, du1), (dv0, dv1) = kc.to_other(kd, np.array([u0, u1]), np.array([v0, v1]))
    d = decode_depth(depth)
    v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]]
    inside = (u >= np.floor(du0)) & (u <= np.ceil(du1)) & (v >= np.floor(dv0)) & (v <= np.ceil(dv1))
    pts = backproject(d, kd, mask=inside)
    if len(pts) == 0:
        return pts
    # the object's depth: the median over the box's central part (where the object is; the
    # edges of a box hold background), or over the whole box when the center has no depth
    f = (1.0 - settings.center_fraction) / 2.0
    cu0, cu1 = du0 + f * (du1 - du0), du1 - f * (du1 - du0)
    cv0, cv1 = dv0 + f * (dv1 - dv0), dv1 - f * (dv1 - dv0)
    center = backproject(d, kd, mask=(u >= np.floor(cu0)) & (u <= np.ceil(cu1)) & (v >= np.floor(cv0))
                         & (v <= np.ceil(cv1)))
    med = float(np.median((center if len(center) else pts)[:, 2]))
    return pts[np.abs(pts[:, 2] - med) <= settings.depth_band_m]


def robust_box(world: np.ndarray, settings: DetectorSettings) -> Box3D:
    """Axis-aligned world box over the ``box_percentiles`` of ``world`` points per axis."""
    lo_p, hi_p = settings.box_percentiles
    lo = np.percentile(world, lo_p, axis=0)
    hi = np.percentile(world, hi_p, axis=0)
    center = (lo + hi) / 2.0
    size = np.maximum(hi - lo, settings.min_box_size_m)
    return Box3D(Pose(tuple(float(c) for c in center)), tuple(float(s) for s in size))
