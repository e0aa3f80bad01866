"""``sensor_msgs/PointCloud2`` as rosbridge sends it (JSON, ``data`` base64) -> numpy.

The x, y, z fields are read with a numpy structured dtype built from the
message's own ``fields`` (offset, datatype), ``point_step``, ``row_step`` and
``is_bigendian``, so any layout works (XYZ, XYZRGB with padding, float64,
organized HxW clouds with padded rows). Points with a non-finite coordinate
(organized clouds mark invalid pixels NaN) are dropped.
"""

from __future__ import annotations

import base64

import numpy as np

# sensor_msgs/PointField datatypes -> numpy type characters
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


class CloudFormatError(ValueError):
    """The PointCloud2 message is inconsistent (missing x/y/z, sizes that do not add up)."""


def cloud_dtype(fields: list[dict], point_step: int, is_bigendian: bool, names=("x", "y", "z")) -> np.dtype:
    """Structured dtype reading ``names`` from one point of ``point_step`` bytes."""
    by_name = {f["name"]: f for f in fields}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise CloudFormatError(f"PointCloud2 has no field(s) {missing} (fields: {sorted(by_name)})")
    order = ">" if is_bigendian else "<"
    formats, offsets = [], []
    for n in names:
        f = by_name[n]
        code = _DATATYPES.get(int(f["datatype"]))
        if code is None:
            raise CloudFormatError(f"PointCloud2 field {n!r} has unknown datatype {f['datatype']}")
        formats.append(order + code)
        offsets.append(int(f["offset"]))
        if int(f["offset"]) + np.dtype(code).itemsize > point_step:
            raise CloudFormatError(f"field {n!r} at offset {f['offset']} overruns point_step {point_step}")
    return np.dtype({"names": list(names), "formats": formats, "offsets": offsets, "itemsize": int(point_step)})


def message_bytes(data) -> bytes:
    """The ``data`` field as bytes: rosbridge's base64 string (or a list of ints)."""
    if isinstance(data, str):
        return base64.b64decode(data)
    if isinstance(data, (bytes, bytearray)):
        return bytes(data)
    return np.asarray(data, dtype=np.uint8).tobytes()


def decode_points(msg: dict) -> np.ndarray:
    """(N, 3) float64 finite x, y, z of a PointCloud2 dict, in the message's ``header.frame_id``."""
    height, width = int(msg["height"]), int(msg["width"])
    point_step, row_step = int(msg["point_step"]), int(msg["row_step"])
    if height == 0 or width == 0:
        return np.zeros((0, 3))
    if row_step < width * point_step:
        raise CloudFormatError(f"row_step {row_step} < width {width} x point_step {point_step}")
    raw = np.frombuffer(message_bytes(msg["data"]), dtype=np.uint8)
    if raw.size < height * row_step:
        raise CloudFormatError(f"data has {raw.size} bytes, expected height {height} x row_step {row_step}")
    rows = raw[: height * row_step].reshape(height, row_step)[:, : width * point_step]
    dtype = cloud_dtype(msg["fields"], point_step, bool(msg.get("is_bigendian", False)))
    pts = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(np.float64)
    return xyz[np.all(np.isfinite(xyz), axis=1)]


def crop_to_box(points: np.ndarray, lo, hi) -> np.ndarray:
    """Rows of (N, 3) ``points`` inside the axis-aligned box [lo, hi]."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return points[np.all((points >= lo) & (points <= hi), axis=1)]

