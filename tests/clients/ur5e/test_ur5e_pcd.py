"""PCD parsing (ascii, binary, extra fields, COUNT > 1) against a brute-force reader; image decoding."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from genmos_clients.ur5e.images import decode_image
from genmos_clients.ur5e.pcd import PCDError, parse_pcd

FIELDS = [("x", 4, "F", 1), ("y", 4, "F", 1), ("z", 4, "F", 1), ("rgb", 4, "U", 1),
          ("normal", 4, "F", 3), ("intensity", 1, "U", 1), ("t", 8, "F", 1)]
FMT = {("F", 4): "f", ("F", 8): "d", ("U", 4): "I", ("U", 1): "B", ("I", 4): "i"}


def header(fields, n, data):
    names = " ".join(f[0] for f in fields)
    return (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {names}\nSIZE {' '.join(str(f[1]) for f in fields)}\n"
            f"TYPE {' '.join(f[2] for f in fields)}\nCOUNT {' '.join(str(f[3]) for f in fields)}\n"
            f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n").encode()


def rows(n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        out.append([*rng.uniform(-2, 2, 3), int(rng.integers(0, 2**24)), *rng.normal(size=3),
                    int(rng.integers(0, 255)), float(i)])
    return out


def brute_force(rs):
    """Reference: the first three values of each row, NaN rows dropped, one point at a time."""
    pts = []
    for r in rs:
        p = [float(np.float32(v)) for v in r[:3]]
        if all(np.isfinite(p)):
            pts.append(p)
    return np.array(pts).reshape(-1, 3)


def binary(rs):
    fmt = "<" + "".join(FMT[(t, s)] * c for _, s, t, c in FIELDS)
    return header(FIELDS, len(rs), "binary") + b"".join(struct.pack(fmt, *r) for r in rs)


def test_binary_with_extra_fields_matches_brute_force():
    rs = rows(300)
    rs[7][1] = float("nan")
    got = parse_pcd(binary(rs))
    assert got.shape == (299, 3) and np.allclose(got, brute_force(rs), atol=1e-6)


def test_ascii_with_extra_fields_matches_brute_force():
    rs = rows(120, seed=1)
    body = "\n".join(" ".join(repr(float(v)) if isinstance(v, float) else str(v) for v in r) for r in rs)
    got = parse_pcd(header(FIELDS, len(rs), "ascii") + body.encode() + b"\n")
    ref = np.array([r[:3] for r in rs])
    assert np.allclose(got, ref)


def test_rdk_layout_xyz_rgb():
    pts = np.array([[0.1, 0.2, 0.3], [-1.0, 0.5, 2.0]], dtype="<f4")
    rec = np.zeros(2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<i4")])
    rec["x"], rec["y"], rec["z"] = pts.T
    data = header([("x", 4, "F", 1), ("y", 4, "F", 1), ("z", 4, "F", 1), ("rgb", 4, "I", 1)], 2, "binary")
    assert np.allclose(parse_pcd(data.replace(b"VERSION 0.7", b"VERSION .7") + rec.tobytes()), pts)


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d[:-5], "truncated"),
    (lambda d: d.replace(b"DATA binary", b"DATA binary_compressed"), "binary_compressed"),
    (lambda d: d.replace(b"POINTS 3", b"POINTS 4"), "does not match WIDTH"),
    (lambda d: d.replace(b"FIELDS x y z", b"FIELDS x y w"), "no 'z' field"),
    (lambda d: d.split(b"DATA")[0], "no DATA line"),
])
def test_bad_pcd_is_refused_with_a_reason(mutate, match):
    fields = [("x", 4, "F", 1), ("y", 4, "F", 1), ("z", 4, "F", 1)]
    data = header(fields, 3, "binary") + np.zeros(9, "<f4").tobytes()
    with pytest.raises(PCDError, match=match):
        parse_pcd(mutate(data))


def test_viam_raw_images_decode():
    rgba = b"RGBA" + struct.pack(">II", 3, 2) + bytes(range(24))
    rgb = decode_image(rgba, "image/vnd.viam.rgba")
    assert rgb.shape == (2, 3, 3) and rgb[1, 2].tolist() == [20, 21, 22]
    depth = b"DEPTHMAP" + struct.pack(">QQ", 3, 2) + np.array([0, 1000, 2500, 10, 20, 30], ">u2").tobytes()
    d = decode_image(depth, "image/vnd.viam.dep")
    assert d.dtype == np.float32 and d.shape == (2, 3) and d[0].tolist() == pytest.approx([0.0, 1.0, 2.5])
    assert decode_image(b"", "pointcloud/pcd") is None


def test_png_decodes_to_rgb():
    import io

    from PIL import Image

    img = np.zeros((4, 5, 3), np.uint8)
    img[1, 2] = (10, 200, 30)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    assert np.array_equal(decode_image(buf.getvalue(), "image/png"), img)
