"""SpotRobot (the Robot protocol) over the real bosdyn-client against the fake Spot."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import yaml
from fake_spot import H, W
from genmos_clients.spot.frames import matrix_to_pose
from genmos_clients.spot.main import make_robot
from spot_test_config import AGENT_YAML, spot_section

from genmos.client.geometry import look_at, optical_to_camera, quat_to_matrix
from genmos.client.types import Find, MoveViewpoint


def _robot(fake, **extra):
    section = yaml.safe_load(spot_section(fake, **extra))["spot"]
    args = argparse.Namespace(robot="127.0.0.1", agent_config=yaml.safe_load(AGENT_YAML))
    return make_robot(args, section)


def _close(a, b, tol=1e-4):
    np.testing.assert_allclose(a.position, b.position, atol=tol)
    np.testing.assert_allclose(quat_to_matrix(a.orientation), quat_to_matrix(b.orientation), atol=tol)


def test_pose_cloud_moves_detections_find_and_stop(fake, spot_env):
    with _robot(fake, power_off_at_exit="true") as robot:
        # camera pose: the hand sensor (optical) turned x-forward, from the image snapshot
        _close(robot.camera_pose(), optical_to_camera(matrix_to_pose(fake.state.world_tform_hand_sensor())))
        cloud = robot.region_cloud()
        lo, hi = robot.region.bounds()
        assert cloud.dtype == np.float32 and cloud.shape[1] == 3 and len(cloud) > 100
        assert np.all((cloud >= lo - 1e-5) & (cloud <= hi + 1e-5))
        assert np.any(np.abs(cloud[:, 2] - 0.7) < 0.01)  # table_a's top, seen from the start
        # a reachable goal: the hand camera ends exactly there (body walked, arm moved)
        goal = look_at((0.1, 0.9, 1.1), (0.08, 1.58, 0.68))
        assert robot.move_to(MoveViewpoint("a1", goal, 3, 0.0))
        _close(robot.camera_pose(), goal)
        assert fake.state.commands[-2:] == ["walk", "arm"]
        obs = robot.observe()
        (det,) = obs.detections
        assert det.label == "cat" and det.box is not None
        assert np.linalg.norm(np.array(det.box.center.position) - [0.08, 1.58, 0.68]) < 0.12
        assert obs.cloud is not None and obs.cloud.dtype == np.float32
        images = robot.camera_images()
        assert images["hand_color"].shape == (H, W, 3) and images["hand_color"].dtype == np.uint8
        assert images["hand_depth"].shape == (H, W) and images["hand_depth"].dtype == np.float32
        assert np.all(np.isfinite(images["hand_depth"])) and images["hand_depth"].max() > 0.2
        # Find: open and close the gripper; the detected declared id is confirmed
        assert robot.signal_find(Find("a2", ("cat",))) == ["cat"] and fake.state.gripper == ["open", "close"]
        # an unreachable goal (2.6 m up) is declined without a command
        n = len(fake.state.commands)
        assert not robot.move_to(MoveViewpoint("a3", look_at((0.5, 0.5, 2.6), (1.5, 0.5, 2.6)), 4, 0.0))
        assert len(fake.state.commands) == n
        robot.stop()
        assert fake.state.stops == 1
    assert fake.state.commands[-1] == "safe_power_off" and not fake.state.powered
    assert fake.state.lease_holder == ""


def test_bad_settings_and_region_are_named_before_connecting(fake, spot_env):
    with pytest.raises(ValueError, match=r"spot\.cloud\.stride must be a number \(integer\)"), \
            _robot(fake, cloud="{stride: 1.5}"):
        pass
    args = argparse.Namespace(robot="127.0.0.1", agent_config={"objects": [{"id": "cat"}]})
    with pytest.raises(ValueError, match="search_region.region_size"), \
            make_robot(args, yaml.safe_load(spot_section(fake))["spot"]):
        pass
    assert fake.state.commands == [] and fake.state.lease_holder == ""


def test_an_unknown_image_source_is_a_clear_error(fake, spot_env):
    msg = r"no image source \['hand_depth_typo'\]; its sources are .*'hand_color_image'"
    with _robot(fake, hand="{depth_source: hand_depth_typo}") as robot, pytest.raises(ValueError, match=msg):
        robot.camera_pose()
    assert fake.state.lease_holder == ""  # the lease is returned after the error too


def test_a_wrong_or_missing_robot_ca_is_a_clear_connect_error(fake, spot_env, tmp_path):
    from fake_spot import make_certs
    from genmos_clients.spot.connection import SpotConnectError

    (tmp_path / "other").mkdir()
    other_ca, _, _ = make_certs(tmp_path / "other")  # a CA that did not sign the robot's certificate
    with pytest.raises(SpotConnectError, match=r"cannot reach Spot at 127\.0\.0\.1:\d+ .*spot\.ca_cert"), \
            _robot(fake, ca_cert=str(other_ca)):
        pass
    with pytest.raises(SpotConnectError, match="cannot load the robot CA certificate '/nonexistent/ca.pem'"), \
            _robot(fake, ca_cert="/nonexistent/ca.pem"):
        pass
    assert fake.state.token == ""  # never logged in
