"""MovoRobot (real roslibpy, asyncio transport) against the fake rosbridge MOVO, in process."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
from genmos_clients.movo import kinematics
from genmos_clients.movo.robot import MovoRobot, RosbridgeConnectionLost, RosbridgeUnreachable
from genmos_clients.movo.settings import MovoSettings
from movo_fake import HEAD, MOVE_BASE, TORSO, FakeRosbridge

from genmos.client.geometry import camera_to_optical, look_at, quat_to_matrix
from genmos.client.types import Find, MoveViewpoint

REGION = ([1.4, 0.0, 0.8], [3.2, 3.2, 1.6])


def robot(fake, **section) -> MovoRobot:
    section = {"detection_labels": {"7": "cat"}, "detection_timeout_s": 1.0, **section}
    return MovoRobot(MovoSettings.from_dict(section), fake.url, region=REGION)


def move(goal, node=1) -> MoveViewpoint:
    return MoveViewpoint(f"a{node}", goal, node, 0.0)


def optical(pose) -> np.ndarray:
    p = camera_to_optical(pose)
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = quat_to_matrix(p.orientation), p.position
    return m


def wait_for(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.02)
    return cond()


def test_pose_cloud_move_observe_find_and_stop(fake):
    with robot(fake) as r:
        np.testing.assert_allclose(optical(r.camera_pose()), fake.sim.link("kinect2_rgb_optical_frame"), atol=1e-6)
        cloud = r.region_cloud()
        lo, hi = np.subtract(REGION[0], np.divide(REGION[1], 2)), np.add(REGION[0], np.divide(REGION[1], 2))
        assert cloud.dtype == np.float32 and len(cloud) > 500
        assert np.all(cloud >= lo - 1e-6) and np.all(cloud <= hi + 1e-6)
        # every point is a world point of the fake (floor, table or target), back in the world frame
        d = np.min(np.linalg.norm(cloud[:200, None, :] - fake.sim.points[None, :, :], axis=2), axis=1)
        assert d.max() < 1e-5
        assert r.observe().detections == ()  # the cat is not in view at the start

        goal = look_at((0.8, -0.3, 1.3), fake.sim.target)
        assert r.move_to(move(goal))
        reached = r.camera_pose()
        np.testing.assert_allclose(reached.position, goal.position, atol=1e-4)
        np.testing.assert_allclose(quat_to_matrix(reached.orientation), quat_to_matrix(goal.orientation), atol=1e-4)
        (det,) = r.observe().detections
        assert det.label == "cat"
        np.testing.assert_allclose(det.box.center.position, fake.sim.target, atol=1e-4)
        base = fake.goals[MOVE_BASE][-1]["target_pose"]
        assert base["header"]["frame_id"] == "map"
        assert fake.goals[TORSO][-1]["trajectory"]["joint_names"] == ["linear_joint"]
        assert fake.goals[HEAD][-1]["trajectory"]["joint_names"] == ["pan_joint", "tilt_joint"]

        assert r.signal_find(Find("f1", ("cat",))) == ["cat"]
        assert wait_for(lambda: fake.speech) and fake.speech[-1] == "I found the cat"
        r.stop()
        assert wait_for(lambda: fake.twists)
        assert fake.twists[-1] == {"linear": {"x": 0.0, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}


def test_a_view_from_where_the_base_stands_moves_only_torso_and_head(fake):
    with robot(fake) as r:
        # a view the torso and head give from the base's current pose (0, 0, 0)
        goal = kinematics.forward(r.s.kinematics, kinematics.JointGoal(0.0, 0.0, 0.0, 0.2, -0.3, -0.2))
        assert r.move_to(move(goal))
        assert fake.goals[MOVE_BASE] == [] and len(fake.goals[TORSO]) == 1 and len(fake.goals[HEAD]) == 1
        np.testing.assert_allclose(r.camera_pose().position, goal.position, atol=1e-4)


def test_an_unreachable_height_is_reached_as_closely_as_the_torso_allows(fake):
    with robot(fake) as r:
        goal = look_at((1.0, -0.5, 2.0), fake.sim.target)
        assert r.move_to(move(goal))
        assert fake.sim.torso == pytest.approx(0.472)
        reached = r.camera_pose()
        assert reached.position[2] < 1.6
        ray = fake.sim.target - np.asarray(reached.position)
        fwd = quat_to_matrix(reached.orientation)[:, 0]
        np.testing.assert_allclose(fwd, ray / np.linalg.norm(ray), atol=1e-3)  # still looking at the target
        assert [d.label for d in r.observe().detections] == ["cat"]


def test_an_aborted_base_goal_fails_the_move(fake, caplog):
    fake.abort_base_goals = 1
    with robot(fake) as r, caplog.at_level(logging.WARNING, logger="genmos_clients.movo"):
        before = list(fake.sim.base)
        assert r.move_to(move(look_at((1.0, 0.5, 1.3), (2.0, 0.5, 1.0)))) is False
        assert fake.sim.base == before
        assert "move_base goal ended ABORTED: Failed to find a valid plan" in caplog.text
        assert r.move_to(move(look_at((1.0, 0.5, 1.3), (2.0, 0.5, 1.0)), 2))  # the next one works


def test_a_rejected_trajectory_fails_the_move(fake, caplog):
    with robot(fake, torso_joint="torso_joint") as r, caplog.at_level(logging.WARNING, logger="genmos_clients.movo"):
        assert r.move_to(move(look_at((1.0, 0.5, 1.3), (2.0, 0.5, 1.0)))) is False
        assert "torso goal ended REJECTED" in caplog.text


def test_a_goal_that_never_ends_times_out_and_is_cancelled(fake, caplog):
    fake.hang_base_goals = True
    with robot(fake, base_timeout_s=0.5) as r, caplog.at_level(logging.WARNING, logger="genmos_clients.movo"):
        assert r.move_to(move(look_at((1.0, 0.5, 1.3), (2.0, 0.5, 1.0)))) is False
        assert "move_base goal timed out after 0.5 s" in caplog.text
        assert wait_for(lambda: any(a == MOVE_BASE for a, _ in fake.cancels))
        gid = next(g for a, g in fake.cancels if a == MOVE_BASE)
        assert gid.startswith("goal_")


def test_stop_cancels_the_goals_in_flight(fake):
    fake.hang_base_goals = True
    with robot(fake, base_timeout_s=30) as r:
        import threading
        t = threading.Thread(target=r.move_to, args=(move(look_at((1.0, 0.5, 1.3), (2.0, 0.5, 1.0))),), daemon=True)
        t.start()
        assert wait_for(lambda: fake.goals[MOVE_BASE])
        r.stop()
        assert wait_for(lambda: fake.twists and any(a == MOVE_BASE for a, _ in fake.cancels))
        t.join(5)
        assert not t.is_alive()  # the preempted goal ended the move


def test_camera_pose_from_a_posestamped_topic_goes_through_tf(fake):
    fake.sim.base = [0.3, 0.2, 0.4]
    with robot(fake, camera_pose_topic="/movo/camera_pose") as r:
        np.testing.assert_allclose(optical(r.camera_pose()), fake.sim.link("kinect2_rgb_optical_frame"), atol=1e-6)


def test_nod_signal_and_declared_confirmation(fake):
    with robot(fake, find_signal="nod", confirm_find="declared") as r:
        assert r.move_to(move(look_at((0.8, -0.3, 1.3), fake.sim.target)))
        tilt = fake.sim.tilt
        n = len(fake.goals[HEAD])
        assert r.signal_find(Find("f", ("cat", "dog"))) == ["cat", "dog"]
        down, back = (g["trajectory"]["points"][-1] for g in fake.goals[HEAD][n:])
        assert down["positions"][1] == pytest.approx(tilt - 0.3)  # tilt_sign -1: down is negative
        assert back["positions"][1] == pytest.approx(tilt)
        # durations from the joint states: 0.3 rad at 0.5 rad/s
        assert down["time_from_start"]["secs"] + down["time_from_start"]["nsecs"] * 1e-9 == pytest.approx(0.6)


def test_a_missing_action_server_is_named():
    fake = FakeRosbridge(actions=(TORSO, HEAD))
    try:
        with pytest.raises(ConnectionError, match="action server /movo_move_base .* sent no status"):
            robot(fake).connect()
    finally:
        fake.close()


def test_an_unreachable_rosbridge_is_a_clear_error():
    r = MovoRobot(MovoSettings.from_dict({"connect_timeout_s": 0.5}), "ws://127.0.0.1:9")
    with pytest.raises(RosbridgeUnreachable, match="cannot reach rosbridge at ws://127.0.0.1:9 within 0.5 s"):
        r.connect()


def test_unpublished_topics_are_named_at_connect_and_observe_can_send_a_cloud(fake, caplog):
    fake.unpublished = {"/genmos/detections"}
    with caplog.at_level(logging.WARNING, logger="genmos_clients.movo"), robot(fake, observe_cloud=True) as r:
        assert "topic /genmos/detections (vision_msgs/Detection3DArray) is not published" in caplog.text
        assert "/kinect2/sd/points" not in caplog.text
        obs = r.observe()
        assert obs.cloud is not None and obs.cloud.dtype == np.float32 and len(obs.cloud) > 500


def _seconds(point) -> float:
    return point["time_from_start"]["secs"] + point["time_from_start"]["nsecs"] * 1e-9


def test_trajectory_durations_come_from_the_joint_states_or_the_worst_case(fake):
    goal = look_at((0.8, -0.3, 1.3), fake.sim.target)
    fake.sim.torso = 0.1
    with robot(fake) as r:  # /joint_states: torso starts at 0.1
        assert r.move_to(move(goal))
        torso_to = fake.goals[TORSO][-1]["trajectory"]["points"][-1]
        assert _seconds(torso_to) == pytest.approx(abs(torso_to["positions"][0] - 0.1) / 0.05, abs=1e-6)
    fake.sim.torso = 0.1
    with robot(fake, joint_states_topic=None) as r:  # unknown start: as if from the farther limit
        assert r.move_to(move(goal))
        torso_to = fake.goals[TORSO][-1]["trajectory"]["points"][-1]
        worst = max(torso_to["positions"][0], 0.472 - torso_to["positions"][0])
        assert _seconds(torso_to) == pytest.approx(worst / 0.05, abs=1e-6)


def test_rosbridge_gone_for_good_fails_calls_and_stop_says_so(caplog):
    fake = FakeRosbridge()
    r = robot(fake, stop_reconnect_timeout_s=0.5).connect()
    try:
        r.camera_pose()
        fake.close()  # rosbridge goes away and stays away
        assert wait_for(lambda: not r.conn.alive())
        with pytest.raises(RosbridgeConnectionLost, match="lost"):
            r.camera_pose()
        with pytest.raises(RosbridgeConnectionLost):
            r.move_to(move(look_at((1.0, 0.5, 1.3), (2.0, 0.5, 1.0))))
        with caplog.at_level(logging.ERROR, logger="genmos_clients.movo"):
            r.stop()
        assert "stop: rosbridge at ws://127.0.0.1" in caplog.text and "runstop" in caplog.text
    finally:
        r.close()
