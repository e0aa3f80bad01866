"""Viam camera images (``Camera.get_images`` NamedImages) -> numpy for ``camera_images()``.

JPEG and PNG decode with Pillow (as the SDK's ``viam.media.utils.pil`` does) to HxWx3 uint8
RGB; Viam's raw RGBA (``image/vnd.viam.rgba``: "RGBA", width, height as big-endian uint32,
then RGBA bytes) to RGB; Viam's raw depth (``image/vnd.viam.dep``: 8-byte magic, width and
height as big-endian uint64, then big-endian uint16 millimetres) to HxW float32 metres
(0 = no reading stays 0). Other MIME types are skipped.
"""

from __future__ import annotations

import io
import logging

import numpy as np

log = logging.getLogger("genmos_clients.ur5e")

JPEG, PNG = "image/jpeg", "image/png"
VIAM_RGBA, VIAM_DEPTH = "image/vnd.viam.rgba", "image/vnd.viam.dep"


def decode_image(data: bytes, mime_type: str) -> np.ndarray | None:
    """One image's bytes -> RGB uint8 (H, W, 3) or depth float32 m (H, W); None if not an image type we read."""
    mime = str(mime_type).removesuffix("+lazy")
    if mime in (JPEG, PNG):
        from PIL import Image

        with Image.open(io.BytesIO(data)) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    if mime == VIAM_RGBA:
        if len(data) < 12 or data[:4] != b"RGBA":
            raise ValueError("Viam RGBA image has no RGBA header")
        w, h = int.from_bytes(data[4:8], "big"), int.from_bytes(data[8:12], "big")
        px = np.frombuffer(data, dtype=np.uint8, count=w * h * 4, offset=12).reshape(h, w, 4)
        return px[:, :, :3].copy()
    if mime == VIAM_DEPTH:
        if len(data) < 24:
            raise ValueError("Viam depth image is shorter than its 24-byte header")
        w, h = int.from_bytes(data[8:16], "big"), int.from_bytes(data[16:24], "big")
        mm = np.frombuffer(data, dtype=">u2", count=w * h, offset=24).reshape(h, w)
        return (mm.astype(np.float32) / 1000.0)
    return None
