"""SearchRegion: grid frame conventions, round trips, rotation, outside points, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from genmos.errors import InvalidInputError, InvalidKeyError, InvalidPoseError
from genmos.octree import SearchRegion


def yaw_quat(deg: float) -> tuple:
    return tuple(Rotation.from_euler("z", deg, degrees=True).as_quat())  # scipy is (x, y, z, w)


def test_axis_aligned_conventions():
    reg = SearchRegion(center=(1.0, 2.0, 0.5), region_size=(1.6, 1.6, 0.8), octree_size=16, res=0.1)
    # the cube is centered on the region center: grid coordinate S/2 is the center
    np.testing.assert_allclose(
        reg.world_to_grid_coords(np.array([[1.0, 2.0, 0.5]])), [[8.0, 8.0, 8.0]]
    )
    keys, inside = reg.world_to_grid(np.array([[1.05, 2.0, 0.5], [0.25, 1.25, 0.15]]))
    assert keys.tolist() == [[8, 8, 8], [0, 0, 4]] and inside.tolist() == [True, True]
    np.testing.assert_allclose(reg.grid_to_world(np.array([[8, 8, 8]])), [[1.05, 2.05, 0.55]])
    # level 1 node (4, 4, 4) covers ground cells 8..9: center at grid coordinate 9
    np.testing.assert_allclose(reg.grid_to_world(np.array([[4, 4, 4]]), level=1), [[1.1, 2.1, 0.6]])
    assert reg.max_level == 4


def test_region_mask_cells_outside_the_box_are_outside():
    reg = SearchRegion((0, 0, 0), (1.6, 1.6, 0.8), 16, 0.1)
    m = reg.region_mask()
    assert m.shape == (16, 16, 16) and m.sum() == 16 * 16 * 8
    assert m[:, :, 4:12].all() and not m[:, :, :4].any() and not m[:, :, 12:].any()
    # a point in the cube but above the box is outside, never clipped
    _keys, inside = reg.world_to_grid(
        np.array([[0.0, 0.0, 0.6], [0.0, 0.0, 0.3], [5.0, 0.0, 0.0], [np.nan, 0, 0]])
    )
    assert inside.tolist() == [False, True, False, False]


@settings(max_examples=30, deadline=None)
@given(
    yaw=st.floats(-180, 180),
    pitch=st.floats(-80, 80),
    roll=st.floats(-180, 180),
    seed=st.integers(0, 10_000),
)
def test_round_trips_on_rotated_regions(yaw, pitch, roll, seed):
    q = tuple(Rotation.from_euler("zyx", [yaw, pitch, roll], degrees=True).as_quat())
    reg = SearchRegion((0.3, -1.0, 2.0), (3.0, 2.0, 1.0), 32, 0.1, rotation=q)
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-3, 3, (200, 3)) + reg.center
    np.testing.assert_allclose(
        reg.grid_coords_to_world(reg.world_to_grid_coords(pts)), pts, atol=1e-9
    )
    keys, inside = reg.world_to_grid(pts)
    # inside points: their cell center maps back into the same cell
    back, inside2 = reg.world_to_grid(reg.grid_to_world(keys[inside]))
    assert inside2.all() and np.array_equal(back, keys[inside])
    # inside iff the point's region-frame coordinates put its cell center in the box
    local = (pts - reg.center) @ reg.R
    cell_center_local = (np.floor(local / 0.1 + 16) + 0.5 - 16) * 0.1
    expect = (np.abs(local) < 1.6).all(axis=1) & (
        (cell_center_local >= -reg.region_size / 2) & (cell_center_local < reg.region_size / 2)
    ).all(axis=1)
    assert np.array_equal(inside, expect)


def test_rotated_region_axes():
    # region yawed by 90 deg: the grid +i axis points along world +y
    reg = SearchRegion((0, 0, 0), (3.2, 3.2, 3.2), 32, 0.1, rotation=yaw_quat(90))
    c = reg.world_to_grid_coords(np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(c, [[26.0, 16.0, 16.0], [16.0, 26.0, 16.0]], atol=1e-9)
    # a camera looking along world +y looks along grid +i
    pos, R = reg.pose_world_to_grid(np.array([0.0, 1.0, 0.0, *yaw_quat(90)]))
    np.testing.assert_allclose(pos, [26.0, 16.0, 16.0], atol=1e-9)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-9)


def test_rotated_region_corner_outside():
    # a box yawed by 45 deg: along world +x its corner is at 0.707 m, along its own axis (x = y) at 0.5
    reg = SearchRegion((0, 0, 0), (1.0, 1.0, 1.0), 16, 0.1, rotation=yaw_quat(45))
    pts = np.array(
        [[0.45, 0.0, 0.0], [0.75, 0.0, 0.0], [0.3, 0.3, 0.0], [0.4, 0.4, 0.0], [0.0, 0.0, 0.6]]
    )
    _, inside = reg.world_to_grid(pts)
    assert inside.tolist() == [True, False, True, False, False]


@pytest.mark.parametrize(
    "kwargs, err",
    [
        ({"octree_size": 24}, InvalidInputError),
        ({"octree_size": 256}, InvalidInputError),
        ({"octree_size": 1}, InvalidInputError),
        ({"res": 0.0}, InvalidInputError),
        ({"res": float("nan")}, InvalidInputError),
        ({"center": (0, np.nan, 0)}, InvalidInputError),
        ({"region_size": (1, -1, 1)}, InvalidInputError),
        ({"rotation": (0, 0, 0, 2.0)}, InvalidPoseError),
        ({"rotation": (np.nan, 0, 0, 1.0)}, InvalidPoseError),
    ],
)
def test_bad_region_arguments(kwargs, err):
    args = {"center": (0, 0, 0), "region_size": (1, 1, 1), "octree_size": 16, "res": 0.1}
    args.update(kwargs)
    with pytest.raises(err):
        SearchRegion(**args)


def test_bad_pose_and_keys():
    reg = SearchRegion((0, 0, 0), (1, 1, 1), 16, 0.1)
    with pytest.raises(InvalidPoseError):
        reg.pose_world_to_grid(np.array([np.nan, 0, 0, 0, 0, 0, 1]))
    with pytest.raises(InvalidPoseError):
        reg.pose_world_to_grid(np.array([0, 0, 0, 0, 0, 0, 0.5]))
    with pytest.raises(InvalidPoseError):
        reg.pose_world_to_grid(np.array([0, 0, 0, 0, 0, 1]))
    with pytest.raises(InvalidKeyError):
        reg.grid_to_world(np.array([[8, 0, 0]]), level=1)
    with pytest.raises(InvalidInputError):
        reg.world_to_grid(np.zeros((4, 2)))
