"""genmos.client.geometry against scipy's rotations and hand-checked frames."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from genmos.client.geometry import (
    camera_to_optical,
    clip_to_reach,
    look_at,
    matrix_to_quat,
    optical_to_camera,
    quat_from_yaw_pitch,
    quat_to_matrix,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    yaw_pitch_from_quat,
)
from genmos.client.types import Pose

RNG = np.random.default_rng(7)


def _same_rotation(q1, q2, atol=1e-9):
    return np.allclose(Rotation.from_quat(q1).as_matrix(), Rotation.from_quat(q2).as_matrix(), atol=atol)


@pytest.mark.parametrize("i", range(20))
def test_yaw_pitch_matches_scipy_intrinsic_zy(i):
    yaw, pitch = RNG.uniform(-np.pi, np.pi), RNG.uniform(-1.5, 1.5)
    expected = Rotation.from_euler("ZY", [yaw, pitch]).as_quat()  # intrinsic z then y
    q = quat_from_yaw_pitch(yaw, pitch)
    assert _same_rotation(q, expected)
    assert np.allclose(yaw_pitch_from_quat(q), (yaw, pitch), atol=1e-9)


def test_positive_pitch_looks_down():
    fwd = quat_to_matrix(quat_from_yaw_pitch(0.0, 0.3))[:, 0]
    assert fwd[2] < 0 and fwd[0] > 0


def test_matrix_quat_round_trip_against_scipy():
    for q in Rotation.random(50, random_state=3).as_quat():
        assert np.allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
        back = matrix_to_quat(Rotation.from_quat(q).as_matrix())
        assert _same_rotation(back, q) and back[3] >= 0


def test_non_unit_quaternion_is_refused_with_the_order_expected():
    with pytest.raises(ValueError, match="unit length"):
        quat_to_matrix((0.0, 0.0, 0.0, 2.0))
    with pytest.raises(ValueError, match="x, y, z, w"):
        quat_to_matrix((0.0, 0.0, 1.0))


def test_wxyz_xyzw_are_inverse_and_reorder():
    q = (0.1, 0.2, 0.3, 0.9)
    assert quat_xyzw_to_wxyz(q) == (0.9, 0.1, 0.2, 0.3)
    assert quat_wxyz_to_xyzw(quat_xyzw_to_wxyz(q)) == q


def test_look_at_points_x_axis_at_target_without_roll():
    for _ in range(30):
        p, t = RNG.uniform(-3, 3, 3), RNG.uniform(-3, 3, 3)
        pose = look_at(p, t)
        r = quat_to_matrix(pose.orientation)
        d = (t - p) / np.linalg.norm(t - p)
        assert np.allclose(r[:, 0], d, atol=1e-9)
        assert abs(r[2, 1]) < 1e-9  # +y horizontal: no roll
        assert r[2, 2] >= -1e-12  # +z not upside down
    with pytest.raises(ValueError, match="coincides"):
        look_at((1, 2, 3), (1, 2, 3))


def test_optical_frame_axes():
    # An optical camera with identity orientation looks along world +z, x right, y down.
    cam = optical_to_camera(Pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))
    r = quat_to_matrix(cam.orientation)
    assert np.allclose(r[:, 0], [0, 0, 1])  # forward = optical z
    assert np.allclose(r[:, 1], [-1, 0, 0])  # left = -optical x
    assert np.allclose(r[:, 2], [0, -1, 0])  # up = -optical y
    # A level camera looking along world +x has its optical z along +x and optical y down.
    opt = camera_to_optical(Pose((1.0, 2.0, 3.0)))
    ro = quat_to_matrix(opt.orientation)
    assert np.allclose(ro[:, 2], [1, 0, 0]) and np.allclose(ro[:, 1], [0, 0, -1])
    assert opt.position == (1.0, 2.0, 3.0)


def test_optical_camera_round_trip_against_scipy():
    for q in Rotation.random(20, random_state=5).as_quat():
        pose = Pose((0.5, -1.0, 2.0), tuple(q))
        back = camera_to_optical(optical_to_camera(pose))
        assert _same_rotation(back.orientation, q)
        # REP-103: camera_link -> *_optical_frame is roll -pi/2, pitch 0, yaw -pi/2.
        camera_r_optical = Rotation.from_euler("xyz", [-np.pi / 2, 0.0, -np.pi / 2])
        expected = (Rotation.from_quat(q) * camera_r_optical.inv()).as_quat()
        assert _same_rotation(optical_to_camera(pose).orientation, expected)


def test_clip_inside_is_unchanged_and_outside_slides_along_the_view_ray():
    lo, hi = (0.0, 0.0, 0.5), (2.0, 2.0, 1.5)
    inside = look_at((1.0, 1.0, 1.0), (3.0, 1.0, 1.0))
    assert clip_to_reach(inside, lo, hi) == inside
    # Behind the box on the ray's line: slides forward into the box, same orientation.
    goal = look_at((-1.0, 1.0, 1.0), (5.0, 1.0, 1.0))
    got = clip_to_reach(goal, lo, hi)
    assert np.allclose(got.position, (0.0, 1.0, 1.0)) and got.orientation == goal.orientation


def test_clip_to_a_rail_keeps_aim_at_the_goal_view_ray():
    # A 1 m rail along x at y = 0, z = 1.2: a goal above the rail looking at a shelf at x=0.5,y=2.
    lo, hi = (0.0, 0.0, 1.2), (1.0, 0.0, 1.2)
    goal = look_at((0.5, 0.5, 1.6), (0.5, 2.0, 1.0))
    got = clip_to_reach(goal, lo, hi, look_distance=1.0)
    assert np.allclose(got.position, (0.5, 0.0, 1.2))
    fwd_goal = quat_to_matrix(goal.orientation)[:, 0]
    aim = np.array(goal.position) + 1.0 * fwd_goal
    fwd = quat_to_matrix(got.orientation)[:, 0]
    to_aim = (aim - np.array(got.position)) / np.linalg.norm(aim - np.array(got.position))
    assert np.allclose(fwd, to_aim, atol=1e-9)


def test_clip_refuses_inverted_reach():
    with pytest.raises(ValueError, match="exceeds"):
        clip_to_reach(Pose((0.0, 0.0, 0.0)), (1, 0, 0), (0, 1, 1))


def test_transform_points_matches_scipy():
    from genmos.client.geometry import transform_points

    pts = RNG.uniform(-2, 2, size=(40, 3))
    for q in Rotation.random(5, random_state=9).as_quat():
        pose = Pose((0.3, -0.7, 1.2), tuple(q))
        expected = Rotation.from_quat(q).apply(pts) + np.array(pose.position)
        assert np.allclose(transform_points(pose, pts), expected, atol=1e-12)
    # a point 1 m ahead of an optical frame lies 1 m along the camera's +x axis
    cam = look_at((1.0, 2.0, 1.2), (1.0, 5.0, 1.2))
    ahead = transform_points(camera_to_optical(cam), [[0.0, 0.0, 1.0]])[0]
    assert np.allclose(ahead, (1.0, 3.0, 1.2))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        transform_points(cam, [1.0, 2.0, 3.0])
