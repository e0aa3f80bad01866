"""OccupancyOctree: voxelization, merge, fill below, inflation, states, coarse levels, bad clouds, files."""

import numpy as np
import pytest

from genmos.errors import InvalidInputError, InvalidPointCloudError
from genmos.octree import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyOctree,
    SearchRegion,
    filter_cloud,
    load_point_cloud,
)


@pytest.fixture
def region():
    # 16^3 cube at 0.1 m; region box z in [0, 1.6)
    return SearchRegion(
        center=(0.0, 0.0, 0.8), region_size=(1.6, 1.6, 1.6), octree_size=16, res=0.1
    )


def test_voxelize_drops_nan_and_outside(region):
    occ = OccupancyOctree(region)
    pts = np.array(
        [
            [0.05, 0.05, 0.85],
            [0.06, 0.07, 0.88],
            [np.nan, 0, 0],
            [np.inf, 0, 1],
            [5.0, 0, 0.5],
            [-0.75, -0.75, 0.05],
        ],
        dtype=np.float32,
    )
    assert occ.insert_point_cloud(pts) == 3
    assert occ.num_occupied == 2
    assert occ.occupied[8, 8, 8] and occ.occupied[0, 0, 0]
    assert occ.version == 1


def test_merge_and_version(region):
    occ = OccupancyOctree(region)
    occ.insert_point_cloud(np.array([[0.05, 0.05, 0.85]]))
    v = occ.version
    occ.insert_point_cloud(np.array([[0.05, 0.05, 0.85]]))  # nothing new
    assert occ.version == v
    occ.insert_point_cloud(np.array([[0.35, 0.05, 0.85]]))
    # merged: the first cell is still occupied
    assert occ.version == v + 1 and occ.num_occupied == 2
    occ.insert_point_cloud(np.array([[9.0, 9.0, 9.0]]))  # only outside points: no change, no error
    assert occ.version == v + 1


@pytest.mark.parametrize(
    "cloud",
    [
        np.zeros((0, 3)),
        np.full((5, 3), np.nan),
        np.zeros((4, 2)),
        np.zeros(3),
        np.array([["a", "b", "c"]]),
    ],
)
def test_bad_clouds_raise_and_leave_state(region, cloud):
    occ = OccupancyOctree(region)
    occ.insert_point_cloud(np.array([[0.05, 0.05, 0.85]]))
    before, v = occ.occupied.copy(), occ.version
    with pytest.raises(InvalidPointCloudError):
        occ.insert_point_cloud(cloud)
    assert np.array_equal(occ.occupied, before) and occ.version == v


def test_bad_sensor_origin_leaves_state(region):
    occ = OccupancyOctree(region)
    with pytest.raises(InvalidInputError):
        occ.insert_point_cloud(np.array([[0.05, 0.05, 0.85]]), sensor_origin=(np.nan, 0, 0))
    assert occ.num_occupied == 0 and occ.version == 0


def test_states_free_from_sensor_rays(region):
    occ = OccupancyOctree(region)
    # sensor at cell (2, 8, 8) center, surface at cell (12, 8, 8)
    origin = region.grid_to_world(np.array([[2, 8, 8]]))[0]
    hit = region.grid_to_world(np.array([[12, 8, 8]]))
    occ.insert_point_cloud(hit, sensor_origin=origin)
    st = occ.state(np.array([[i, 8, 8] for i in range(16)]))
    assert st[12] == OCCUPIED
    assert (st[2:12] == FREE).all()
    assert (st[13:] == UNKNOWN).all() and (st[:2] == UNKNOWN).all()
    assert occ.state(np.array([[5, 3, 8]]))[0] == UNKNOWN  # off the ray


def test_fill_below(region):
    occ = OccupancyOctree(region, fill_below=True)
    table_top = region.grid_to_world(np.array([[5, 5, 6], [6, 5, 6]]))
    occ.insert_point_cloud(table_top)
    st = occ.state(np.array([[5, 5, k] for k in range(16)]))
    assert (st[:7] == OCCUPIED).all() and (st[7:] == UNKNOWN).all()
    # fill is solid, not an occluding surface
    assert occ.solid[6, 5, :7].all() and occ.num_occupied == 2
    plain = OccupancyOctree(region)
    plain.insert_point_cloud(table_top)
    assert plain.solid.sum() == 2


def test_inflation_and_is_free(region):
    occ = OccupancyOctree(region, inflation=0.2)
    p = region.grid_to_world(np.array([[8, 8, 8]]))
    occ.insert_point_cloud(p)
    q = region.grid_to_world(np.array([[8, 8, 8], [10, 8, 8], [11, 8, 8], [9, 9, 8], [10, 10, 8]]))
    # distance in cells: 0, 2, 3, sqrt 2, sqrt 8 > 2
    assert occ.is_free(q).tolist() == [False, False, True, False, True]
    assert occ.is_free(np.array([[5.0, 5.0, 5.0], [np.nan, 0, 0]])).tolist() == [
        False,
        False,
    ]  # outside
    no_infl = OccupancyOctree(region)
    no_infl.insert_point_cloud(p)
    assert no_infl.is_free(q).tolist() == [False, True, True, True, True]


def test_coarse_levels_any_occupied_below(region):
    occ = OccupancyOctree(region)
    occ.insert_point_cloud(region.grid_to_world(np.array([[5, 9, 2]])))
    assert occ.occupied_at(np.array([[5, 9, 2], [5, 9, 3]]), level=0).tolist() == [True, False]
    assert occ.occupied_at(np.array([[2, 4, 1], [2, 4, 0]]), level=1).tolist() == [True, False]
    assert occ.occupied_at(np.array([[1, 2, 0], [0, 0, 0]]), level=2).tolist() == [True, False]
    assert occ.occupied_at(np.array([[0, 0, 0]]), level=4).tolist() == [True]
    with pytest.raises(InvalidInputError):
        occ.occupied_at(np.array([[0, 0, 0]]), level=5)


def test_load_point_cloud_files(tmp_path):
    import open3d as o3d

    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (500, 3))
    np.save(tmp_path / "c.npy", pts.astype(np.float32))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    o3d.io.write_point_cloud(str(tmp_path / "c.ply"), pcd)
    o3d.io.write_point_cloud(str(tmp_path / "c.pcd"), pcd)
    for name in ("c.npy", "c.ply", "c.pcd"):
        got = load_point_cloud(tmp_path / name)
        assert got.dtype == np.float32 and got.shape == (500, 3)
        np.testing.assert_allclose(got, pts, atol=1e-6)
    down = load_point_cloud(tmp_path / "c.npy", voxel_size=0.5)
    assert 0 < down.shape[0] < 500
    with pytest.raises(InvalidPointCloudError):
        load_point_cloud(tmp_path / "missing.ply")
    (tmp_path / "c.txt").write_text("1 2 3\n")
    with pytest.raises(InvalidPointCloudError):
        load_point_cloud(tmp_path / "c.txt")


def test_outlier_removal_drops_a_far_point():
    rng = np.random.default_rng(1)
    pts = np.vstack([rng.normal(0, 0.05, (300, 3)), [[5.0, 5.0, 5.0]]])
    kept = filter_cloud(pts, remove_outliers=True)
    assert kept.shape[0] < 301 and not np.any(np.all(np.isclose(kept, 5.0), axis=1))
