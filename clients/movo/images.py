"""``sensor_msgs/Image`` as rosbridge sends it (``data`` base64) -> numpy, for ``camera_images()``.

Color encodings (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``) become HxWx3 uint8
RGB; depth encodings become HxW float32 metres: ``16UC1`` (millimetres, as kinect2_bridge
publishes; 0 = no reading -> NaN) and ``32FC1`` (metres). Rows are read with the message's
``step`` (row padding allowed) and ``is_bigendian``.
"""

from __future__ import annotations

import numpy as np

from .cloud import message_bytes

_COLOR = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]), "bgra8": (4, [2, 1, 0]),
          "mono8": (1, [0, 0, 0])}
_DEPTH = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}


class ImageFormatError(ValueError):
    """Unknown encoding or sizes that do not add up."""


def decode_image(msg: dict) -> np.ndarray:
    """HxWx3 uint8 RGB or HxW float32 depth (m) of a sensor_msgs/Image dict."""
    h, w, step, enc = int(msg["height"]), int(msg["width"]), int(msg["step"]), str(msg["encoding"])
    if enc in _COLOR:
        channels, order = _COLOR[enc]
        itemsize, dtype = channels, np.dtype("u1")
    elif enc in _DEPTH:
        dtype = np.dtype(_DEPTH[enc]).newbyteorder(">" if msg.get("is_bigendian") else "<")
        itemsize = dtype.itemsize
    else:
        raise ImageFormatError(f"unsupported image encoding {enc!r} (known: {sorted(_COLOR) + sorted(_DEPTH)})")
    raw = np.frombuffer(message_bytes(msg["data"]), dtype=np.uint8)
    if step < w * itemsize or raw.size < h * step:
        raise ImageFormatError(f"image {w}x{h} {enc}: step {step} and {raw.size} data bytes do not fit")
    rows = np.ascontiguousarray(raw[: h * step].reshape(h, step)[:, : w * itemsize])
    if enc in _COLOR:
        return np.ascontiguousarray(rows.reshape(h, w, channels)[:, :, order])
    depth = rows.view(dtype).reshape(h, w).astype(np.float32)
    if dtype.kind == "u":
        depth = np.where(depth > 0, depth / 1000.0, np.nan).astype(np.float32)
    return depth
