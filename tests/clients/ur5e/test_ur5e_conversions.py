"""Viam pose <-> GenMOS pose (mm / m, orientation vector in degrees / quaternion) against scipy,
rigid transforms, the camera mount, snapping and levelling."""

from __future__ import annotations

import numpy as np
import pytest
from genmos_clients.ur5e.conversions import (
    compose,
    inverse,
    pose_from_viam,
    pose_to_viam,
    transform_points,
)
from genmos_clients.ur5e.motion import camera_from_ee, ee_goal, level_angle, snap_to_viewpoint
from scipy.spatial.transform import Rotation
from viam.proto.common import Pose as ViamPose

from genmos.client.geometry import look_at
from genmos.client.types import Pose


def ov_reference(o, theta_deg) -> np.ndarray:
    """Independent reference: R = Rz(lon) Ry(lat) Rz(theta) (intrinsic ZYZ), the RDK's definition."""
    o = np.asarray(o, float) / np.linalg.norm(o)
    lat = np.arccos(np.clip(o[2], -1, 1))
    lon = np.arctan2(o[1], o[0]) if 1 - abs(o[2]) > 1e-9 else 0.0
    return Rotation.from_euler("ZYZ", [lon, lat, np.radians(theta_deg)]).as_matrix()


def random_quats(n, seed=0):
    return Rotation.random(n, random_state=seed).as_quat()  # (x, y, z, w)


def test_identity_and_known_orientations():
    p = pose_to_viam(Pose((0.1, -0.2, 0.3)))
    assert (p.x, p.y, p.z) == pytest.approx((100.0, -200.0, 300.0))
    assert (p.o_x, p.o_y, p.o_z, p.theta) == pytest.approx((0, 0, 1, 0), abs=1e-9)
    # +90 deg about y points the frame's z along +x: o = (1, 0, 0), theta 0
    q = Rotation.from_euler("y", 90, degrees=True).as_quat()
    p = pose_to_viam(Pose((0, 0, 0), tuple(q)))
    assert (p.o_x, p.o_y, p.o_z, p.theta) == pytest.approx((1, 0, 0, 0), abs=1e-6)
    # a tool pointing straight down: o_z = -1
    q = Rotation.from_euler("x", 180, degrees=True).as_quat()
    assert pose_to_viam(Pose((0, 0, 0), tuple(q))).o_z == pytest.approx(-1.0, abs=1e-9)


def test_quaternion_to_viam_matches_the_zyz_reference():
    for q in random_quats(60, seed=1):
        pos = np.random.default_rng(int(abs(q[0]) * 1e6)).uniform(-1, 1, 3)
        p = pose_to_viam(Pose(tuple(pos), tuple(q)))
        assert np.allclose([p.x, p.y, p.z], pos * 1000.0)
        assert np.linalg.norm([p.o_x, p.o_y, p.o_z]) == pytest.approx(1.0, abs=1e-9)
        assert np.allclose(ov_reference([p.o_x, p.o_y, p.o_z], p.theta), Rotation.from_quat(q).as_matrix(), atol=1e-6)


def test_viam_to_quaternion_matches_the_zyz_reference():
    rng = np.random.default_rng(2)
    for _ in range(60):
        o = rng.normal(size=3)
        o /= np.linalg.norm(o)
        theta = rng.uniform(-180, 180)
        xyz = rng.uniform(-900, 900, 3)
        pose = pose_from_viam(ViamPose(x=xyz[0], y=xyz[1], z=xyz[2], o_x=o[0], o_y=o[1], o_z=o[2], theta=theta))
        assert np.allclose(pose.position, xyz / 1000.0)
        assert pose.orientation[3] >= 0
        assert np.allclose(Rotation.from_quat(pose.orientation).as_matrix(), ov_reference(o, theta), atol=1e-6)


def test_round_trip_and_poles():
    for q in [*random_quats(50, seed=3), (0, 0, 0, 1), (1, 0, 0, 0), (0, 0, 1, 0),
              tuple(Rotation.from_euler("x", 180, degrees=True).as_quat())]:
        back = pose_from_viam(pose_to_viam(Pose((0.5, 0.25, -0.125), tuple(q))))
        assert np.allclose(back.position, (0.5, 0.25, -0.125))
        assert abs(abs(np.dot(back.orientation, q)) - 1.0) < 1e-9
    # an unset orientation (all zeros) reads as the identity, as in the RDK
    assert pose_from_viam(ViamPose(x=1000)).orientation == pytest.approx((0, 0, 0, 1))
    with pytest.raises(ValueError, match="unit length"):
        pose_to_viam(Pose((0, 0, 0), (0, 0, 0, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        pose_from_viam(ViamPose(x=float("nan"), o_z=1))


def test_compose_inverse_and_points_match_matrices():
    qs = random_quats(2, seed=4)
    a, b = Pose((1, 2, 3), tuple(qs[0])), Pose((-0.5, 0.1, 0.2), tuple(qs[1]))

    def mat(p):
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = Rotation.from_quat(p.orientation).as_matrix(), p.position
        return m

    assert np.allclose(mat(compose(a, b)), mat(a) @ mat(b))
    assert np.allclose(mat(inverse(a)), np.linalg.inv(mat(a)))
    pts = np.random.default_rng(5).uniform(-1, 1, (10, 3))
    assert np.allclose(transform_points(a, pts), (mat(a) @ np.c_[pts, np.ones(10)].T).T[:, :3])


MOUNT = Pose((0.0, -0.06, 0.04), tuple(Rotation.from_euler("z", 30, degrees=True).as_quat()))


def test_mount_round_trip_puts_the_camera_on_the_goal():
    goal = look_at((0.4, 0.1, 0.6), (0.95, 0.25, 0.36))
    ee = ee_goal(goal, MOUNT)
    cam = camera_from_ee(ee, MOUNT)
    assert np.allclose(cam.position, goal.position)
    assert abs(abs(np.dot(cam.orientation, goal.orientation)) - 1) < 1e-9
    # the optical z axis (out of the lens) is GenMOS's camera +x
    optical = Rotation.from_quat(compose(ee, MOUNT).orientation).as_matrix()
    assert np.allclose(optical[:, 2], Rotation.from_quat(goal.orientation).as_matrix()[:, 0])


def test_level_angle_maximises_the_up_axis_against_brute_force():
    rng = np.random.default_rng(6)
    for q in random_quats(30, seed=7):
        ee = Pose(tuple(rng.uniform(-0.5, 0.5, 3)), tuple(q))
        d = level_angle(ee, MOUNT)

        grid = np.linspace(-np.pi, np.pi, 3601)
        r_cam = (Rotation.from_quat(q) * Rotation.from_euler("z", np.append(grid, d)[:, None])
                 * Rotation.from_quat(MOUNT.orientation)).as_matrix()     # world_R_optical per wrist angle
        up_z = -r_cam[:, 2, 1]                                            # world z of optical -y
        assert d is not None and up_z[-1] >= up_z[:-1].max() - 1e-6
    # looking straight down along the wrist axis: every roll is as level as any other
    down = Pose((0, 0, 0.5), tuple(Rotation.from_euler("x", 180, degrees=True).as_quat()))
    assert level_angle(down, Pose((0, 0, 0))) is None


def test_snap_picks_the_nearest_viewpoint_like_brute_force():
    rng = np.random.default_rng(8)
    vps = [Pose(tuple(rng.uniform(-1, 1, 3)), tuple(q)) for q in random_quats(12, seed=9)]
    for _ in range(50):
        goal = Pose(tuple(rng.uniform(-1, 1, 3)))
        i, vp = snap_to_viewpoint(goal, vps)
        d = [np.linalg.norm(np.subtract(v.position, goal.position)) for v in vps]
        assert i == int(np.argmin(d)) and vp is vps[i]
    # equal distance: the smaller rotation wins
    same = [Pose((1, 0, 0), tuple(Rotation.from_euler("z", 90, degrees=True).as_quat())), Pose((1, 0, 0))]
    assert snap_to_viewpoint(Pose((0, 0, 0)), same)[0] == 1
    with pytest.raises(ValueError):
        snap_to_viewpoint(Pose((0, 0, 0)), [])
