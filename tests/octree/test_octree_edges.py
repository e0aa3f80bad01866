"""Edge cases found by mutation testing (docs/testing.md): boxes prior against a dense
reference, the serialization header, cloud filtering and file errors."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from genmos.errors import InvalidInputError, InvalidPointCloudError
from genmos.octree import OctreeBelief, SearchRegion, boxes_prior, filter_cloud, load_point_cloud


@pytest.fixture
def region():
    return SearchRegion(center=(0.0, 0.0, 0.4), region_size=(1.2, 1.0, 0.8), octree_size=16, res=0.1)


def test_boxes_prior_matches_a_dense_per_box_reference(region):
    boxes = [
        ((0.31, -0.12, 0.2), (0.3, 0.1, 0.2), 0.5),  # weight below 1: the max keeps 1
        ((-0.2, 0.25, 0.45), (0.45, 0.2, 0.15), 7.0),  # asymmetric in x, y, z
        ((-0.1, 0.2, 0.45), (0.2, 0.3, 0.3), 3.0),  # overlaps the previous one: largest wins
    ]
    got = boxes_prior(region, boxes).values(0)
    mask = region.region_mask()
    want = mask.astype(float)
    for i, j, k in np.argwhere(mask):  # plain loop: one cell at a time
        c = region.grid_to_world(np.array([[i, j, k]]))[0]
        for center, size, w in boxes:
            if all(abs(c[a] - center[a]) <= size[a] / 2 for a in range(3)):
                want[i, j, k] = max(want[i, j, k], w)
    assert np.array_equal(got, want)
    assert (want == 7.0).sum() > 0 and (want == 3.0).sum() > 0 and not np.any(want == 0.5)


def test_boxes_prior_includes_cells_exactly_on_the_box_faces():
    # res 1/8 m: cell centers and box faces are exact binary fractions
    reg = SearchRegion(center=(0.0, 0.0, 0.5), region_size=(1.0, 1.0, 1.0), octree_size=8, res=0.125)
    v = boxes_prior(reg, [((0.0625, 0.0625, 0.5625), (0.25, 0.25, 0.25), 4.0)]).values(0)
    inside = np.argwhere(v == 4.0)
    assert len(inside) == 27  # centers at -0.0625, 0.0625, 0.1875 on each axis: faces included
    assert np.array_equal(np.unique(inside[:, 0]), [3, 4, 5])


@pytest.mark.parametrize(
    "boxes, match",
    [
        ([], "at least one box"),
        ([((0, 0, 0.4), (0.1, 0.1, 0.1), 0.0)], "weight must be > 0"),
        ([((0, 0, 0.4), (0.1, 0.1, 0.1), float("nan"))], "weight must be > 0"),
        ([((0, 0, 0.4), (0.1, -0.1, 0.1), 2.0)], "prior box size"),
        ([((0, float("inf"), 0.4), (0.1, 0.1, 0.1), 2.0)], "prior box center"),
    ],
)
def test_boxes_prior_errors_name_the_field(region, boxes, match):
    with pytest.raises(InvalidInputError, match=match):
        boxes_prior(region, boxes)


def _header(version=1, size=8, scale=0):
    return b"GMOB" + struct.pack("<HHq", version, size, scale)


def test_serialization_keeps_a_negative_scale_exactly():
    b = OctreeBelief(4)
    every = np.argwhere(np.ones((4, 4, 4)))
    for _ in range(5):  # drive the scale exponent far below zero
        b.update(every, 1e-300)
    assert b.log_normalizer < -1000
    b2 = OctreeBelief.from_bytes(b.to_bytes())
    assert b2.log_normalizer == b.log_normalizer
    assert np.array_equal(b2.prob(every), b.prob(every))


@pytest.mark.parametrize(
    "data, match",
    [
        (b"GMOB" + b"\x00" * 11, "not a serialized OctreeBelief"),  # one byte short of a header
        (b"XMOB" + _header()[4:] + zlib.compress(b"\x00" * 8 * 512), "not a serialized OctreeBelief"),
        (_header(version=2) + zlib.compress(b"\x00" * 8 * 512), r"version 2, size 8"),
        (_header(size=12) + zlib.compress(b"\x00" * 8 * 1728), r"size 12"),
        (_header(size=1) + zlib.compress(b"\x00" * 8), r"size 1\)"),
        (_header(size=512) + zlib.compress(b""), r"size 512"),
        (_header() + b"not zlib", "corrupt OctreeBelief data"),
        (_header() + zlib.compress(b"\x00" * 8 * 511), "wrong length"),
    ],
)
def test_from_bytes_refuses_bad_headers_with_a_reason(data, match):
    with pytest.raises(InvalidInputError, match=match):
        OctreeBelief.from_bytes(data)


def test_from_bytes_accepts_the_smallest_size_and_a_header_without_values():
    two = OctreeBelief(2)
    assert np.array_equal(OctreeBelief.from_bytes(two.to_bytes()).values(0), two.values(0))
    # an exact-length header followed by empty compressed data is "wrong length", not "not a belief"
    with pytest.raises(InvalidInputError, match="wrong length"):
        OctreeBelief.from_bytes(_header(size=2) + zlib.compress(b""))


def test_filter_cloud_voxel_size_checks_and_small_clouds(tmp_path):
    pts = np.random.default_rng(2).uniform(-1, 1, (20, 3))
    for bad in (0.0, -0.1, float("nan"), float("inf")):
        with pytest.raises(InvalidInputError, match="voxel_size must be > 0"):
            filter_cloud(pts, voxel_size=bad)
    # at most 20 points: outlier removal is skipped (it needs 20 neighbours), nothing dropped
    far = np.vstack([pts[:19], [[9.0, 9.0, 9.0]]])
    assert filter_cloud(far, remove_outliers=True).shape == (20, 3)
    # no option: nothing is removed, even a far point
    many = np.vstack([np.random.default_rng(3).normal(0, 0.05, (300, 3)), [[5.0, 5.0, 5.0]]])
    assert filter_cloud(many).shape == (301, 3)
    np.save(tmp_path / "m.npy", many.astype(np.float32))
    assert load_point_cloud(tmp_path / "m.npy").shape == (301, 3)
    assert load_point_cloud(tmp_path / "m.npy", remove_outliers=True).shape[0] < 301


def test_load_point_cloud_messages(tmp_path):
    with pytest.raises(InvalidPointCloudError, match="point cloud file not found: .*missing.npy"):
        load_point_cloud(tmp_path / "missing.npy")
    (tmp_path / "c.txt").write_text("1 2 3\n")
    with pytest.raises(InvalidPointCloudError, match=r"unsupported point cloud file type '.txt' \(use .npy"):
        load_point_cloud(tmp_path / "c.txt")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InvalidPointCloudError, match="cannot read"):  # pickles are never loaded
        load_point_cloud(tmp_path / "obj.npy")
