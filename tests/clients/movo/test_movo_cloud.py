"""PointCloud2 decoding against a brute-force struct.unpack reference, over several layouts."""

from __future__ import annotations

import base64
import math
import struct

import numpy as np
import pytest
from genmos_clients.movo.cloud import CloudFormatError, crop_to_box, decode_points

_FMT = {7: "f", 8: "d", 5: "i", 2: "B", 4: "H"}
_SIZE = {7: 4, 8: 8, 5: 4, 2: 1, 4: 2}


def make_cloud(points, layout, point_step, big=False, height=1, row_pad=0, rng=None):
    """Pack ``points`` (N, 3) with ``layout`` [(name, offset, datatype)] by hand (struct.pack)."""
    rng = rng or np.random.default_rng(0)
    n = len(points)
    width = n // height
    order = ">" if big else "<"
    rows = []
    for r in range(height):
        row = bytearray()
        for i in range(width):
            p = bytearray(rng.integers(0, 256, point_step, dtype=np.uint8).tobytes())  # garbage padding
            vals = dict(zip("xyz", points[r * width + i]))
            vals.update(rgb=1.0, intensity=7.0)
            for name, off, dt in layout:
                struct.pack_into(order + _FMT[dt], p, off, vals[name] if dt in (7, 8) else int(vals[name]))
            row += p
        row += bytes(row_pad)
        rows.append(bytes(row))
    return {"header": {"frame_id": "cam"}, "height": height, "width": width,
            "fields": [{"name": nm, "offset": off, "datatype": dt, "count": 1} for nm, off, dt in layout],
            "is_bigendian": big, "point_step": point_step, "row_step": width * point_step + row_pad,
            "data": base64.b64encode(b"".join(rows)).decode("ascii"), "is_dense": False}


def reference(msg) -> np.ndarray:
    """Brute force: struct.unpack every point's x, y, z; drop non-finite ones."""
    raw = base64.b64decode(msg["data"])
    fields = {f["name"]: f for f in msg["fields"]}
    order = ">" if msg["is_bigendian"] else "<"
    out = []
    for r in range(msg["height"]):
        for c in range(msg["width"]):
            base = r * msg["row_step"] + c * msg["point_step"]
            p = [struct.unpack_from(order + _FMT[fields[k]["datatype"]], raw, base + fields[k]["offset"])[0] for k in "xyz"]
            if all(math.isfinite(v) for v in p):
                out.append(p)
    return np.array(out, dtype=np.float64).reshape(-1, 3)


LAYOUTS = {
    "xyz_packed": ([("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12),
    "xyzrgb_padded_32": ([("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("rgb", 16, 7)], 32),  # depth_image_proc
    "xyzi_velodyne": ([("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 16, 7)], 22),
    "reordered_fields": ([("rgb", 0, 7), ("z", 4, 7), ("x", 8, 7), ("y", 12, 7)], 16),
    "float64": ([("x", 0, 8), ("y", 8, 8), ("z", 16, 8)], 24),
}


@pytest.mark.parametrize("big", [False, True], ids=["little", "big-endian"])
@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_decode_matches_struct_unpack(name, big):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-3, 3, (60, 3))
    pts[rng.choice(60, 9, replace=False), rng.integers(0, 3, 9)] = np.nan  # invalid depth pixels
    pts[5, 1] = np.inf
    layout, step = LAYOUTS[name]
    msg = make_cloud(pts, layout, step, big=big, rng=rng)
    got, want = decode_points(msg), reference(msg)
    assert got.shape == want.shape and len(got) < 60  # the NaN / inf points are gone
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6 if LAYOUTS[name][0][0][2] == 7 else 0)


def test_organized_cloud_with_row_padding():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-1, 1, (6 * 8, 3))
    pts[::7] = np.nan
    msg = make_cloud(pts, LAYOUTS["xyzrgb_padded_32"][0], 32, height=6, row_pad=40, rng=rng)
    got = decode_points(msg)
    np.testing.assert_allclose(got, reference(msg), atol=1e-6)
    assert len(got) == 48 - len(pts[::7])


def test_data_as_a_list_of_bytes_and_empty_clouds():
    pts = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    msg = make_cloud(pts, LAYOUTS["xyz_packed"][0], 12)
    msg["data"] = list(base64.b64decode(msg["data"]))
    np.testing.assert_allclose(decode_points(msg), pts, atol=1e-6)
    assert decode_points(dict(msg, width=0, data="")).shape == (0, 3)


@pytest.mark.parametrize("change, match", [
    (lambda m: m["fields"].pop(2), "no field"),
    (lambda m: m.update(row_step=5), "row_step"),
    (lambda m: m.update(data=base64.b64encode(b"\0" * 10).decode()), "expected height"),
    (lambda m: m["fields"][0].update(datatype=42), "unknown datatype"),
    (lambda m: m["fields"][2].update(offset=10), "overruns point_step"),
])
def test_inconsistent_messages_are_refused_with_the_reason(change, match):
    msg = make_cloud(np.ones((4, 3)), LAYOUTS["xyz_packed"][0], 12)
    change(msg)
    with pytest.raises(CloudFormatError, match=match):
        decode_points(msg)


def test_crop_keeps_points_inside_the_box():
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 0.5, 0.5], [0.5, 0.5, -0.1]])
    np.testing.assert_array_equal(crop_to_box(pts, [0, 0, 0], [1, 1, 1]), pts[:2])
