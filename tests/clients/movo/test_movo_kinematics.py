"""MOVO kinematics: the client's model against the URDF chain, and goal -> command -> pose round trips."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from genmos_clients.movo import kinematics
from genmos_clients.movo.settings import Kinematics, MovoSettings, SettingsError
from movo_fake import SimMovo

from genmos.client.geometry import camera_to_optical, look_at, quat_to_matrix, yaw_pitch_from_quat
from genmos.client.types import Pose

K = MovoSettings().kinematics


def urdf_camera(q: kinematics.JointGoal) -> np.ndarray:
    """map_tform_kinect2_rgb_optical_frame of MOVO's URDF chain (the fake's, independent of the model)."""
    sim = SimMovo()
    sim.base, sim.torso, sim.pan, sim.tilt = [q.base_x, q.base_y, q.base_yaw], q.torso, q.pan, q.tilt
    return sim.link("kinect2_rgb_optical_frame")


def optical_matrix(pose: Pose) -> np.ndarray:
    p = camera_to_optical(pose)
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = quat_to_matrix(p.orientation), p.position
    return m


def test_the_model_matches_movos_urdf_chain():
    rng = np.random.default_rng(0)
    for _ in range(25):
        q = kinematics.JointGoal(*rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi), rng.uniform(0, 0.472),
                                 *rng.uniform(-1.5, 1.5, 2))
        np.testing.assert_allclose(optical_matrix(kinematics.forward(K, q)), urdf_camera(q), atol=2e-5)


@pytest.mark.parametrize("current_yaw", [0.0, 2.5])
def test_reachable_goals_round_trip_exactly(current_yaw):
    rng = np.random.default_rng(1)
    for _ in range(20):
        pos = np.r_[rng.uniform(-3, 3, 2), rng.uniform(1.15, 1.45)]
        goal = look_at(pos, pos + np.r_[rng.uniform(-1, 1, 2), rng.uniform(-0.8, 0.2)])
        q, reached = kinematics.solve(K, goal, current_yaw)
        assert K.torso_limits[0] <= q.torso <= K.torso_limits[1]
        assert K.pan_limits[0] <= q.pan <= K.pan_limits[1] and K.tilt_limits[0] <= q.tilt <= K.tilt_limits[1]
        np.testing.assert_allclose(reached.position, goal.position, atol=1e-9)
        np.testing.assert_allclose(quat_to_matrix(reached.orientation), quat_to_matrix(goal.orientation), atol=1e-9)
        # and the real chain agrees with the pose the model reports
        np.testing.assert_allclose(urdf_camera(q), optical_matrix(reached), atol=2e-5)


def test_small_turns_pan_the_head_large_turns_turn_the_base():
    goal = look_at((1.0, 0.0, 1.2), (2.0, 0.3, 1.0))  # yaw ~0.29
    q, _ = kinematics.solve(K, goal, current_base_yaw=0.0, turn_base_beyond=0.5)
    assert q.base_yaw == 0.0 and q.pan == pytest.approx(-yaw_pitch_from_quat(goal.orientation)[0])  # pan_sign -1
    q, _ = kinematics.solve(K, goal, current_base_yaw=2.0, turn_base_beyond=0.5)
    assert q.pan == 0.0 and q.base_yaw == pytest.approx(yaw_pitch_from_quat(goal.orientation)[0])


def test_a_goal_above_the_torso_slides_back_along_its_view_ray():
    target = np.array([3.0, 0.0, 0.5])
    goal = look_at((1.5, 0.0, 2.2), target)  # the head cannot get this high
    q, reached = kinematics.solve(K, goal, 0.0)
    assert q.torso == pytest.approx(K.torso_limits[1])
    fwd = quat_to_matrix(reached.orientation)[:, 0]
    to_target = target - np.asarray(reached.position)
    np.testing.assert_allclose(np.cross(fwd, to_target / np.linalg.norm(to_target)), 0, atol=1e-6)  # still aimed
    assert reached.position[2] < 2.2 and reached.position[0] > 1.5  # slid toward the target, lower


def test_tilt_beyond_its_limit_is_clipped():
    k = dataclasses.replace(K, tilt_limits=(-0.8, 0.8))
    goal = look_at((0.0, 0.0, 1.3), (0.3, 0.0, 0.0))  # 1.34 rad down
    q, reached = kinematics.solve(k, goal, 0.0)
    assert q.tilt == pytest.approx(-0.8)  # tilt_sign -1: looking down is negative tilt
    assert yaw_pitch_from_quat(reached.orientation)[1] == pytest.approx(0.8)


def test_the_base_area_limits_x_and_y():
    goal = look_at((5.0, 0.0, 1.3), (6.0, 0.0, 1.3))
    _, reached = kinematics.solve(K, goal, 0.0, base_min=(-1.0, -1.0), base_max=(2.0, 1.0))
    assert reached.position[0] == pytest.approx(2.0)


@pytest.mark.parametrize("section, match", [
    ({"cloud_topc": "/x"}, "unknown key.*cloud_topc"),
    ({"transport": "zmq"}, "transport must be one of"),
    ({"tf_timeout_s": 0}, "tf_timeout_s must be > 0"),
    ({"kinematics": {"torso_limits": [0.5, 0.1]}}, "torso_limits: lower 0.5 exceeds"),
    ({"kinematics": {"pan_sign": 2}}, "pan_sign must be 1 or -1"),
    ({"kinematics": {"offset": 1}}, r"unknown key\(s\) in movo.kinematics"),
    ({"base_reach_min": [0, 0]}, "both base_reach_min and base_reach_max"),
    ({"observe_cloud": "yes"}, "observe_cloud: must be true or false"),
    ({"detection_labels": [1, 2]}, "detection_labels: must be a mapping"),
    ({"kinematics": {"pan_axis": [0, 0]}}, "pan_axis: must be a list of 3 numbers"),
])
def test_bad_settings_name_the_key(section, match):
    with pytest.raises(SettingsError, match=match):
        MovoSettings.from_dict(section)


def test_settings_defaults_are_movos_names():
    s = MovoSettings.from_dict({"detection_labels": {7: "cat"}, "kinematics": {"torso_limits": [0, 0.3]}})
    assert s.detection_labels == {"7": "cat"} and s.kinematics.torso_limits == (0.0, 0.3)
    assert (s.camera_frame, s.cloud_topic, s.move_base_action, s.speech_topic) == (
        "kinect2_rgb_optical_frame", "/kinect2/sd/points", "/movo_move_base", "/movo/voice/text")
    assert isinstance(s.kinematics, Kinematics) and s.kinematics.pan_axis == K.pan_axis
