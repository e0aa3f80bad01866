"""FrustumCamera: pose conventions, analytic frustum, near/far, occlusion."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from genmos.errors import InvalidInputError, InvalidPoseError
from genmos.octree import FrustumCamera, OccupancyOctree, SearchRegion

CAM = FrustumCamera(fov_deg=60.0, aspect=1.0, near=0.2, far=2.0)


def pose(position, yaw=0.0, pitch=0.0, roll=0.0):
    q = Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_quat()
    return np.array([*position, *q])


def analytic_in_frustum(cam, points, pose7):
    """Independent check with scipy rotations and angles: forward distance and view angles."""
    rot = Rotation.from_quat(pose7[3:])
    local = rot.inv().apply(points - pose7[:3])
    x, y, z = local.T
    h = np.radians(cam.fov_deg) / 2
    v = np.arctan(np.tan(h) / cam.aspect)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (
            (x > 0)
            & (np.abs(np.arctan2(y, x)) <= h + 1e-12)
            & (np.abs(np.arctan2(z, x)) <= v + 1e-12)
        )
    return ok & (x >= cam.near) & (x <= cam.far)


def test_hand_computed_poses():
    p = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    assert CAM.in_frustum_world(p, pose((0, 0, 0))).tolist() == [True, False, False, False, False]
    # yaw +90 deg looks along world +y
    assert CAM.in_frustum_world(p, pose((0, 0, 0), yaw=90)).tolist() == [
        False,
        False,
        True,
        False,
        False,
    ]
    # pitch +90 deg about y turns +x into -z: looks down (z up convention)
    assert CAM.in_frustum_world(p, pose((0, 0, 0), pitch=90)).tolist() == [
        False,
        False,
        False,
        False,
        True,
    ]
    assert CAM.in_frustum_world(p, pose((0, 0, 0), pitch=-90)).tolist() == [
        False,
        False,
        False,
        True,
        False,
    ]
    # translated camera
    assert CAM.in_frustum_world(np.array([[3.0, 2.0, 1.0]]), pose((2.0, 2.0, 1.0))).tolist() == [
        True
    ]


def test_fov_edges_horizontal_and_vertical():
    cam = FrustumCamera(fov_deg=90.0, aspect=2.0, near=0.1, far=5.0)  # tan_h = 1, tan_v = 0.5
    p = np.array(
        [[1.0, 0.99, 0], [1.0, 1.01, 0], [1.0, 0, 0.49], [1.0, 0, 0.51], [1.0, -0.99, -0.49]]
    )
    assert cam.in_frustum_world(p, pose((0, 0, 0))).tolist() == [True, False, True, False, True]


def test_near_and_far():
    p = np.array([[0.19, 0, 0], [0.21, 0, 0], [1.99, 0, 0], [2.01, 0, 0]])
    assert CAM.in_frustum_world(p, pose((0, 0, 0))).tolist() == [False, True, True, False]


@pytest.mark.parametrize("seed", range(5))
def test_frustum_matches_analytic_check_on_random_points(seed):
    rng = np.random.default_rng(seed)
    cam = FrustumCamera(
        fov_deg=rng.uniform(30, 120), aspect=rng.uniform(0.5, 2.0), near=0.1, far=rng.uniform(1, 3)
    )
    pz = pose(
        rng.uniform(-1, 1, 3),
        yaw=rng.uniform(-180, 180),
        pitch=rng.uniform(-80, 80),
        roll=rng.uniform(-30, 30),
    )
    # points around the frustum, drawn in the camera frame and moved to the world with scipy
    local = rng.uniform([-0.5, -3, -3], [cam.far + 0.5, 3, 3], (20000, 3))
    pts = Rotation.from_quat(pz[3:]).apply(local) + pz[:3]
    got = cam.in_frustum_world(pts, pz)
    assert got.sum() > 100
    assert np.array_equal(got, analytic_in_frustum(cam, pts, pz))


@pytest.mark.parametrize("seed", range(3))
def test_frustum_keys_equal_brute_force_over_all_cells(seed):
    rng = np.random.default_rng(seed)
    q = Rotation.from_euler("z", rng.uniform(0, 90), degrees=True).as_quat()
    reg = SearchRegion((0.0, 0.0, 1.0), (3.2, 3.0, 2.0), 32, 0.1, rotation=q)
    yaw, pitch = rng.uniform(-180, 180), rng.uniform(-40, 40)
    view = Rotation.from_euler("ZYX", [yaw, pitch, 0], degrees=True).apply([1.0, 0, 0])
    pz = pose(reg.center - 0.8 * view + rng.uniform(-0.2, 0.2, 3), yaw=yaw, pitch=pitch)
    keys = CAM.frustum_keys(reg, pz)
    all_keys = np.argwhere(reg.region_mask())
    expect = all_keys[CAM.in_frustum_world(reg.grid_to_world(all_keys), pz)]
    assert keys.shape[0] > 500
    assert np.array_equal(keys, expect)
    assert np.array_equal(
        CAM.in_frustum_grid(reg, all_keys + 0.5, pz),
        CAM.in_frustum_world(reg.grid_to_world(all_keys), pz),
    )


@pytest.mark.parametrize("aspect", [1.0, 1.33])
def test_frustum_voxel_count_matches_the_pyramid_volume(aspect):
    # Independent of the implementation: the frustum's volume 4 tan(h) tan(v) (far^3 - near^3) / 3
    # divided by the voxel volume (docs: about 3,500 voxels for 60 deg, 0.2-2.0 m at 0.1 m).
    cam = FrustumCamera(fov_deg=60.0, aspect=aspect, near=0.2, far=2.0)
    reg = SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)
    keys = cam.frustum_keys(reg, pose((-0.5, 0.0, 1.2)))
    tan_h = np.tan(np.radians(30.0))
    volume = 4 * tan_h * (tan_h / aspect) * (2.0**3 - 0.2**3) / 3
    assert keys.shape[0] == pytest.approx(volume / 0.1**3, rel=0.02)


def test_frustum_outside_region_is_empty():
    reg = SearchRegion((0.0, 0.0, 0.0), (1.6, 1.6, 1.6), 16, 0.1)
    assert CAM.frustum_keys(reg, pose((10.0, 0, 0))).shape == (0, 3)
    vis, occ = CAM.visible_keys(reg, None, pose((10.0, 0, 0)))
    assert vis.shape == (0, 3) and occ.shape == (0, 3)


def wall_world(x=1.0):
    yy, zz = np.meshgrid(np.arange(-1.5, 1.5, 0.02), np.arange(0.01, 2.39, 0.02))
    return np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], axis=1)


def test_voxel_behind_a_wall_is_occluded_and_in_front_visible():
    reg = SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)
    occ = OccupancyOctree(reg)
    occ.insert_point_cloud(wall_world(1.0))
    cam_pose = pose((-0.5, 0.0, 1.2))
    vis, hidden = CAM.visible_keys(reg, occ, cam_pose)
    frustum = CAM.frustum_keys(reg, cam_pose)
    assert vis.shape[0] + hidden.shape[0] == frustum.shape[0]
    wall_i = reg.world_to_grid(np.array([[1.0, 0.0, 1.2]]))[0][0, 0]
    front = reg.world_to_grid(np.array([[0.5, 0.0, 1.2]]))[0][0]
    behind = reg.world_to_grid(np.array([[1.3, 0.0, 1.2]]))[0][0]
    on_wall = reg.world_to_grid(np.array([[1.0, 0.05, 1.25]]))[0][0]
    vis_set = {tuple(k) for k in vis}
    hid_set = {tuple(k) for k in hidden}
    assert tuple(front) in vis_set and tuple(behind) in hid_set
    assert tuple(on_wall) in vis_set  # the wall's own surface voxel is seen
    assert (vis[:, 0] <= wall_i).all() and (hidden[:, 0] > wall_i).all()
    assert (hidden[:, 0] > wall_i).sum() == (frustum[:, 0] > wall_i).sum()
    # without occlusion everything in the frustum counts as visible
    vis2, hid2 = CAM.visible_keys(reg, occ, cam_pose, occlusion=False)
    assert np.array_equal(vis2, frustum) and hid2.shape == (0, 3)


def test_small_obstacle_shadows_a_cone():
    reg = SearchRegion((0.0, 0.0, 0.0), (3.2, 3.2, 3.2), 32, 0.1)
    occ = OccupancyOctree(reg)
    block = reg.grid_to_world(
        np.array([[x, y, z] for x in (20,) for y in (15, 16) for z in (15, 16)])
    )
    occ.insert_point_cloud(block)
    cam_pose = pose((0.0, 0.0, 0.0))  # grid (16, 16, 16), on a cell corner
    vis, hidden = CAM.visible_keys(reg, occ, cam_pose)
    hid = {tuple(k) for k in hidden}
    assert (25, 15, 15) in hid and (25, 16, 16) in hid  # straight behind the block
    assert (25, 19, 16) not in hid and (18, 16, 16) not in hid  # beside it / in front of it
    assert {(20, 15, 15), (20, 16, 16)} <= {tuple(k) for k in vis}


def test_bad_camera_and_pose():
    for kwargs in (
        {"fov_deg": 0.0},
        {"fov_deg": 180.0},
        {"aspect": 0.0},
        {"near": 2.0, "far": 1.0},
        {"far": float("nan")},
    ):
        with pytest.raises(InvalidInputError):
            FrustumCamera(**kwargs)
    reg = SearchRegion((0.0, 0.0, 0.0), (1.6, 1.6, 1.6), 16, 0.1)
    with pytest.raises(InvalidPoseError):
        CAM.frustum_keys(reg, np.array([0, 0, np.nan, 0, 0, 0, 1.0]))
    with pytest.raises(InvalidPoseError):
        CAM.in_frustum_world(np.zeros((1, 3)), np.array([0, 0, 0, 0, 0, 0, 0.0]))


def test_thick_wall_front_layer_visible_back_layer_occluded():
    reg = SearchRegion((0.0, 0.0, 0.0), (3.2, 3.2, 3.2), 32, 0.1)
    occ = OccupancyOctree(reg)
    keys = np.array([[x, y, z] for x in (22, 23) for y in range(12, 21) for z in range(12, 21)])
    occ.insert_point_cloud(reg.grid_to_world(keys))
    vis, hidden = CAM.visible_keys(reg, occ, pose((0.0, 0.0, 0.0)))
    vis_set, hid_set = as_set(vis), as_set(hidden)
    for y in range(13, 20):
        for z in range(13, 20):
            assert (22, y, z) in vis_set and (23, y, z) in hid_set


def as_set(keys):
    return {tuple(int(v) for v in k) for k in keys}


def test_points_in_the_camera_cell_do_not_blind_it():
    reg = SearchRegion((0.0, 0.0, 0.0), (3.2, 3.2, 3.2), 32, 0.1)
    occ = OccupancyOctree(reg)
    occ.insert_point_cloud(
        np.array([[0.02, 0.01, 0.03]])
    )  # e.g. the robot's own gripper, same cell
    p = pose((0.05, 0.05, 0.05))
    vis, hidden = CAM.visible_keys(reg, occ, p)
    assert hidden.shape == (0, 3) and vis.shape[0] == CAM.frustum_keys(reg, p).shape[0]


def test_points_in_the_camera_cell_do_not_disable_occlusion_behind():
    # the camera's own occupied cell does not occlude, but a wall further along the rays still does
    reg = SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)
    occ = OccupancyOctree(reg)
    occ.insert_point_cloud(wall_world(1.0))
    cam_pose = pose((-0.5, 0.05, 1.25))
    vis_ref, hid_ref = CAM.visible_keys(reg, occ, cam_pose)
    assert hid_ref.shape[0] > 0
    occ.insert_point_cloud(np.array([[-0.48, 0.06, 1.22]]))  # e.g. the robot's gripper, same cell
    vis, hidden = CAM.visible_keys(reg, occ, cam_pose)
    assert as_set(vis) == as_set(vis_ref) and as_set(hidden) == as_set(hid_ref)
