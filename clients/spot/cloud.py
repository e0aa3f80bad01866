"""Depth images -> world-frame point clouds (vectorized numpy).

A Spot depth image (``PIXEL_FORMAT_DEPTH_U16``, ``FORMAT_RAW``) stores
``depth_scale`` units per metre along the optical z axis; 0 and 65535 mean
no return. Pixel (u = column, v = row) back-projects through the pinhole
intrinsics as ``x = z (u - cx) / fx``, ``y = z (v - cy) / fy`` (the
convention of ``bosdyn.client.image.depth_image_to_pointcloud``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from bosdyn.api import image_pb2

from .frames import transform_points, world_tform_sensor

_INVALID_U16 = (0, 65535)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels of an image ``cols`` x ``rows``."""

    fx: float
    fy: float
    cx: float
    cy: float
    cols: int
    rows: int

    @staticmethod
    def from_image(image_response) -> Intrinsics:
        src = image_response.source
        if not src.HasField("pinhole"):
            raise ValueError(f"image source {src.name!r} has no pinhole camera model")
        k = src.pinhole.intrinsics
        img = image_response.shot.image
        cols, rows = (img.cols, img.rows) if img.cols and img.rows else (src.cols, src.rows)
        if not (k.focal_length.x > 0 and k.focal_length.y > 0):
            raise ValueError(f"image source {src.name!r} has non-positive focal lengths")
        return Intrinsics(float(k.focal_length.x), float(k.focal_length.y),
                          float(k.principal_point.x), float(k.principal_point.y), int(cols), int(rows))

    def to_other(self, other: Intrinsics, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates in this camera -> the same rays' pixels in ``other`` (same optical frame)."""
        return ((u - self.cx) / self.fx * other.fx + other.cx, (v - self.cy) / self.fy * other.fy + other.cy)


def decode_depth(image_response) -> np.ndarray:
    """(rows, cols) float32 depth in metres along optical z; NaN where the sensor had no return."""
    img, src = image_response.shot.image, image_response.source
    if img.pixel_format != image_pb2.Image.PIXEL_FORMAT_DEPTH_U16:
        raise ValueError(f"image {src.name!r} is not PIXEL_FORMAT_DEPTH_U16 (got "
                         f"{image_pb2.Image.PixelFormat.Name(img.pixel_format)})")
    if img.format != image_pb2.Image.FORMAT_RAW:
        raise ValueError(f"depth image {src.name!r} must be FORMAT_RAW (got {image_pb2.Image.Format.Name(img.format)})")
    if not src.depth_scale > 0:
        raise ValueError(f"depth image {src.name!r} has no depth_scale")
    raw = np.frombuffer(img.data, dtype="<u2")
    if raw.size != img.rows * img.cols:
        raise ValueError(f"depth image {src.name!r}: {raw.size} pixels for {img.cols}x{img.rows}")
    raw = raw.reshape(img.rows, img.cols)
    depth = raw.astype(np.float32) / np.float32(src.depth_scale)
    depth[(raw == _INVALID_U16[0]) | (raw == _INVALID_U16[1])] = np.nan
    return depth


def backproject(depth: np.ndarray, k: Intrinsics, min_depth: float = 0.0, max_depth: float = np.inf,
                stride: int = 1, mask: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) float64 optical-frame points of the valid pixels (depth in [min, max], ``mask`` true)."""
    depth = np.asarray(depth, dtype=np.float64)
    rows, cols = depth.shape
    v, u = np.mgrid[0:rows:stride, 0:cols:stride]
    z = depth[::stride, ::stride]
    ok = np.isfinite(z) & (z >= min_depth) & (z <= max_depth)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)[::stride, ::stride]
    z, u, v = z[ok], u[ok], v[ok]
    return np.stack([z * (u - k.cx) / k.fx, z * (v - k.cy) / k.fy, z], axis=1)


def depth_cloud_in_world(image_response, world_frame: str, min_depth: float, max_depth: float,
                         stride: int = 1) -> np.ndarray:
    """(N, 3) float64 world-frame points of one depth image (its own transform snapshot)."""
    pts = backproject(decode_depth(image_response), Intrinsics.from_image(image_response),
                      min_depth, max_depth, stride)
    return transform_points(world_tform_sensor(image_response, world_frame), pts)


def crop_to_box(pts: np.ndarray, lo, hi) -> np.ndarray:
    """The points inside the axis-aligned box [lo, hi] as float32 (N, 3)."""
    pts = np.asarray(pts).reshape(-1, 3)
    inside = np.all((pts >= np.asarray(lo)) & (pts <= np.asarray(hi)), axis=1)
    return np.ascontiguousarray(pts[inside], dtype=np.float32)
