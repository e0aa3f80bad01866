"""sensor_msgs/Image decoding, and camera_images() against the fake Kinect."""

from __future__ import annotations

import base64
import time

import numpy as np
import pytest
from genmos_clients.movo.images import ImageFormatError, decode_image
from genmos_clients.movo.robot import MovoRobot
from genmos_clients.movo.settings import MovoSettings
from movo_fake import IMAGE_DEPTH_MM, IMAGE_RGB


def image_msg(rows: np.ndarray, h, w, encoding, step, big=False) -> dict:
    return {"height": h, "width": w, "encoding": encoding, "is_bigendian": int(big), "step": step,
            "data": base64.b64encode(rows.tobytes()).decode("ascii")}


RGB = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding, channels, to_bytes", [
    ("rgb8", 3, lambda im: im),
    ("bgr8", 3, lambda im: im[:, :, ::-1]),
    ("rgba8", 4, lambda im: np.concatenate([im, np.full(im.shape[:2] + (1,), 255, np.uint8)], axis=2)),
    ("bgra8", 4, lambda im: np.concatenate([im[:, :, ::-1], np.zeros(im.shape[:2] + (1,), np.uint8)], axis=2)),
])
def test_color_encodings_become_rgb(encoding, channels, to_bytes):
    rows = to_bytes(RGB).reshape(5, 7 * channels)
    padded = np.concatenate([rows, np.full((5, 3), 9, np.uint8)], axis=1)  # row padding
    out = decode_image(image_msg(padded, 5, 7, encoding, 7 * channels + 3))
    assert out.dtype == np.uint8 and out.shape == (5, 7, 3)
    np.testing.assert_array_equal(out, RGB)


def test_mono8_is_grey_rgb():
    grey = RGB[:, :, 0]
    out = decode_image(image_msg(grey, 5, 7, "mono8", 7))
    np.testing.assert_array_equal(out, np.repeat(grey[:, :, None], 3, axis=2))


@pytest.mark.parametrize("big", [False, True])
def test_depth_16uc1_millimetres_and_32fc1_metres(big):
    mm = np.array([[0, 1000, 2500], [65535, 10, 0]], dtype=np.uint16)
    out = decode_image(image_msg(mm.astype(">u2" if big else "<u2"), 2, 3, "16UC1", 6, big))
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[np.nan, 1.0, 2.5], [65.535, 0.01, np.nan]], rtol=1e-6)
    m = np.array([[0.5, 1.25, np.nan]], dtype=">f4" if big else "<f4")
    np.testing.assert_allclose(decode_image(image_msg(m, 1, 3, "32FC1", 12, big)), m.astype(np.float32))


def test_bad_images_are_refused():
    with pytest.raises(ImageFormatError, match="unsupported image encoding 'yuv422'"):
        decode_image(image_msg(np.zeros(4, np.uint8), 1, 2, "yuv422", 4))
    with pytest.raises(ImageFormatError, match="do not fit"):
        decode_image(image_msg(np.zeros(10, np.uint8), 2, 2, "rgb8", 6))


def test_camera_images_from_the_fake_kinect(fake):
    settings = MovoSettings.from_dict({"image_topics": {"color": "/kinect2/qhd/image_color_rect",
                                                        "depth": "/kinect2/qhd/image_depth_rect"}})
    with MovoRobot(settings, fake.url) as r:
        deadline = time.monotonic() + 5
        while len(r.camera_images()) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        images = r.camera_images()
    np.testing.assert_array_equal(images["color"], IMAGE_RGB)
    expected = np.where(IMAGE_DEPTH_MM > 0, IMAGE_DEPTH_MM / 1000.0, np.nan)
    np.testing.assert_allclose(images["depth"], expected, rtol=1e-6)
