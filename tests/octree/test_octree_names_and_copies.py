"""Refusals name the argument they refuse (pose quaternion, grid coords, region center,
sensor_origin); the frustum's corners by hand, also for a camera wider than 90 degrees; an
occupancy copy is equal and independent; free-space carving from a sensor outside the grid against
the exact voxel traversal of test_octree_raymarch."""

from __future__ import annotations

import numpy as np
import pytest
from test_octree_raymarch import traverse

from genmos.errors import InvalidInputError, InvalidPoseError
from genmos.octree import FREE, FrustumCamera, OccupancyOctree, SearchRegion
from genmos.octree._checks import check_pose7

REGION = SearchRegion((0.0, 0.0, 0.8), (1.6, 1.6, 1.6), 16, 0.1)


def test_refusals_name_the_argument():
    with pytest.raises(InvalidPoseError, match="^pose quaternion"):
        check_pose7([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    cam = FrustumCamera()
    with pytest.raises(InvalidInputError, match=r"^grid coords must be a numeric \(N, 3\) array, got shape \(2, 2\)$"):
        cam.in_frustum_grid(REGION, np.zeros((2, 2)), [0, 0, 0.8, 0, 0, 0, 1])
    with pytest.raises(InvalidInputError, match=r"^grid coords must be a numeric \(N, 3\) array"):
        REGION.grid_coords_to_world(np.zeros((4,)))
    with pytest.raises(InvalidInputError, match=r"^region center must be 3 finite numbers, got \[0.0, nan, 0.0\]$"):
        SearchRegion((0.0, float("nan"), 0.0), (1.6, 1.6, 1.6), 16, 0.1)
    with pytest.raises(InvalidInputError, match=r"^sensor_origin must be 3 finite numbers"):
        OccupancyOctree(REGION).insert_point_cloud(np.zeros((3, 3)), sensor_origin=(0.0, 0.0))


@pytest.mark.parametrize("fov, aspect", [(60.0, 1.0), (120.0, 1.0), (100.0, 0.5)])
def test_frustum_corners_by_hand(fov, aspect):
    cam = FrustumCamera(fov_deg=fov, aspect=aspect, near=0.3, far=2.5)
    th = np.tan(np.radians(fov / 2))
    tv = th / aspect
    want = [(d, sy * d * th, sz * d * tv) for d in (0.3, 2.5) for sy in (-1, 1) for sz in (-1, 1)]
    assert np.allclose(cam.corners_camera(), want, rtol=1e-12)


def test_an_occupancy_copy_is_equal_and_independent():
    occ = OccupancyOctree(REGION, fill_below=True, inflation=0.2)
    rng = np.random.default_rng(0)
    occ.insert_point_cloud(REGION.grid_to_world(rng.integers(0, 16, size=(30, 3))),
                           sensor_origin=REGION.grid_coords_to_world(np.array([[8.2, 8.3, 8.4]]))[0])
    cp = occ.copy()
    assert (cp.region, cp.fill_below, cp.inflation, cp.version) == (occ.region, True, 0.2, occ.version)
    assert np.array_equal(cp.occupied, occ.occupied) and np.array_equal(cp.inflated(), occ.inflated())
    keys = np.argwhere(np.ones((16, 16, 16), bool))
    assert np.array_equal(cp.state(keys), occ.state(keys))
    cp.insert_point_cloud(REGION.grid_to_world(np.array([[1, 1, 1], [14, 2, 3]])))
    assert not occ.occupied[1, 1, 1] and cp.occupied[1, 1, 1]


@pytest.mark.parametrize("seed", [0, 1])
def test_carving_from_a_sensor_outside_the_grid_marks_only_crossed_cells(seed):
    rng = np.random.default_rng(seed)
    occ = OccupancyOctree(REGION)
    S = REGION.octree_size
    origin_g = np.array([-3.3, 7.7, 18.6])  # outside the grid (x < 0, z > 16)
    hits_g = rng.uniform(0.5, 15.5, size=(12, 3))
    occ.insert_point_cloud(REGION.grid_coords_to_world(hits_g), sensor_origin=REGION.grid_coords_to_world(origin_g[None])[0])
    all_keys = np.argwhere(np.ones((S, S, S), bool))
    free = {tuple(int(v) for v in k) for k in all_keys[occ.state(all_keys) == FREE]}
    must, may = set(), set()
    for h in hits_g:
        segs = traverse(origin_g, np.floor(h) + 0.5, S)[:-1]  # in-grid cells up to the hit voxel, excluded
        may |= {c for c, _ in segs}
        must |= {c for c, length in segs if length >= 0.51}
    occupied = {tuple(int(v) for v in k) for k in occ.occupied_keys()}
    assert free <= may
    assert must - occupied <= free
    assert len(free) >= 0.8 * len(may - occupied) > 0
