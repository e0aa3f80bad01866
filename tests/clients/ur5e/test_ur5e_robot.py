"""UR5eRobot (the real Viam client in this process) against the fake machine (the SDK's server in a
subprocess): poses, cloud, detections, moves, refusals, snapping, levelling, the motion service,
images, Find, stop, a dropped connection; and the credential / config checks."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from genmos_clients.ur5e.config import UR5eConfigError, parse_config
from genmos_clients.ur5e.connection import (
    MachineUnreachable,
    ViamConnectionError,
    connect,
    read_credentials,
)
from genmos_clients.ur5e.robot import UR5eRobot
from scipy.spatial.transform import Rotation
from ur5e_helpers import MOUNT_POS, START_CAM, START_LOOK, mount_matrix, optical_matrix, section

from genmos.client.geometry import look_at
from genmos.client.types import Find, MoveViewpoint, Pose

CUP = (0.95, 0.25, 0.36)   # the fake's target
BOXES = [((-0.3, -0.8, -0.01), (1.3, 0.8, 0.0)), ((0.7, -0.4, 0.0), (1.2, 0.4, 0.3)),
         ((0.9, 0.2, 0.31), (1.0, 0.3, 0.41))]   # the fake's surfaces: its table top, far table, cup


def robot_on(fake, **over):
    cfg = parse_config(section(**over))
    ctx = connect(fake.address, cfg.connection)
    sdk, machine = ctx.__enter__()
    return ctx, sdk, UR5eRobot(sdk, machine, cfg, ["cup"])


def rot(pose: Pose) -> np.ndarray:
    return Rotation.from_quat(pose.orientation).as_matrix()


def test_poses_cloud_moves_detections_images_find_and_stop(fake_viam, caplog):
    fake = fake_viam()
    ctx, sdk, r = robot_on(fake)
    try:
        start = r.camera_pose()
        assert np.allclose(start.position, START_CAM, atol=1e-6)
        fwd = np.subtract(START_LOOK, START_CAM) / np.linalg.norm(np.subtract(START_LOOK, START_CAM))
        assert np.allclose(rot(start)[:, 0], fwd, atol=1e-6)          # GenMOS camera +x = the lens axis
        assert r.observe().detections == ()

        cloud = r.region_cloud()
        assert cloud.dtype == np.float32 and cloud.ndim == 2 and len(cloud) > 100
        on_a_surface = np.zeros(len(cloud), bool)
        for lo, hi in BOXES:
            on_a_surface |= np.all((cloud >= np.subtract(lo, 1e-4)) & (cloud <= np.add(hi, 1e-4)), axis=1)
        assert on_a_surface.all()                                     # camera frame -> world is right
        lo, hi = (-0.3, -0.8, -0.005), (0.6, 0.0, 0.2)
        cropped = UR5eRobot(sdk, r.machine, r.cfg, ["cup"], crop=(lo, hi)).region_cloud()
        inside = np.all((cloud >= lo) & (cloud <= hi), axis=1)
        assert 0 < len(cropped) < len(cloud) and len(cropped) == inside.sum()
        assert np.all((cropped >= lo) & (cropped <= hi))

        goal = look_at((0.4, 0.1, 0.6), CUP)
        assert r.move_to(MoveViewpoint("m1", goal, 3, 1.0))
        got = r.camera_pose()
        assert np.allclose(got.position, goal.position, atol=1e-6) and np.allclose(rot(got), rot(goal), atol=1e-6)
        ee_expected = optical_matrix(goal.position, CUP) @ np.linalg.inv(mount_matrix())
        assert np.allclose(fake.details("move_to_position")[-1], ee_expected[:3, 3], atol=2e-4)

        with caplog.at_level(logging.WARNING, logger="genmos_clients.ur5e"):
            dets = r.observe().detections
        assert [(d.label, d.box) for d in dets] == [("cup", None)] and dets[0].score == pytest.approx(0.9)
        assert "'dining table' is not a search target" in caplog.text

        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="genmos_clients.ur5e"):
            assert not r.move_to(MoveViewpoint("m2", look_at((1.2, 0.6, 0.6), CUP), 4, 1.0))
        assert "out of reach" in caplog.text
        assert np.allclose(r.camera_pose().position, goal.position, atol=1e-6)   # it stayed

        images = r.camera_images()
        assert images["color"].shape == (4, 6, 3) and (images["color"] == [200, 30, 30]).all()
        assert images["depth"].dtype == np.float32
        assert np.allclose(images["depth"].ravel(), np.arange(24) / 1000.0)

        assert r.signal_find(Find("f1", ("cup",))) == ["cup"]
        assert fake.count("gripper_open") == 1 and fake.count("gripper_grab") == 1
        r.stop()
        assert fake.count("arm_stop") == 1 and fake.count("gripper_stop") == 1
    finally:
        ctx.__exit__(None, None, None)
    assert sdk.loop.is_closed()


def test_snapping_and_levelling(fake_viam):
    fake = fake_viam()
    rolled = Rotation.from_quat(look_at((0.35, 0.2, 0.6), CUP).orientation) * Rotation.from_euler("x", 35, degrees=True)
    vps = [{"position": [0.2, -0.3, 0.5], "orientation": list(look_at((0.2, -0.3, 0.5), CUP).orientation)},
           {"position": [0.35, 0.2, 0.6], "orientation": list(rolled.as_quat())}]
    ctx, _, r = robot_on(fake, snap={"enabled": True, "viewpoints": vps}, level={"enabled": True})
    try:
        planned = look_at((0.4, 0.25, 0.55), CUP)                     # nearest known viewpoint: the second
        assert r.move_to(MoveViewpoint("m1", planned, 1, 1.0))
        r_cam = rolled.as_matrix()                                    # optical axes: right, down, forward
        opt = np.eye(4)
        opt[:3, :3], opt[:3, 3] = np.stack([-r_cam[:, 1], -r_cam[:, 2], r_cam[:, 0]], axis=1), (0.35, 0.2, 0.6)
        ee_vp = (opt @ np.linalg.inv(mount_matrix()))[:3, 3]
        assert np.allclose(fake.details("move_to_position")[-1], ee_vp, atol=2e-4)
        joints = fake.details("move_to_joint_positions")
        assert len(joints) == 1 and abs(joints[0][5]) == pytest.approx(35.0, abs=0.5)   # the roll undone
        cam = rot(r.camera_pose())
        assert abs(cam[2, 1]) < 1e-3 and cam[2, 2] > 0                # image rows level, up is up
        assert np.allclose(cam[:, 0], rolled.as_matrix()[:, 0], atol=1e-6)   # still looking along the ray
    finally:
        ctx.__exit__(None, None, None)


def test_motion_service_moves_the_arm_in_the_world_frame(fake_viam):
    fake = fake_viam()
    ctx, _, r = robot_on(fake, motion={"use_motion_service": True})
    try:
        goal = look_at((0.3, 0.3, 0.5), CUP)
        assert r.move_to(MoveViewpoint("m1", goal, 2, 1.0))
        assert fake.count("motion_move:arm-1:world") == 1 and fake.count("move_to_position") == 0
        assert np.allclose(r.camera_pose().position, goal.position, atol=1e-6)
        assert not r.move_to(MoveViewpoint("m2", look_at((1.3, 0.0, 0.5), CUP), 3, 1.0))   # refused: False
    finally:
        ctx.__exit__(None, None, None)


def test_a_dropped_connection_raises_and_stop_reports_it(fake_viam):
    fake = fake_viam(drop_on_move=0)
    ctx, sdk, r = robot_on(fake)
    try:
        with pytest.raises(MachineUnreachable, match="lost the Viam machine"):
            r.move_to(MoveViewpoint("m1", look_at((0.4, 0.1, 0.6), CUP), 0, 1.0))
        with pytest.raises(RuntimeError, match="stop could not reach the machine"):
            r.stop()
    finally:
        ctx.__exit__(None, None, None)
    assert fake.count("dropped") == 1 and sdk.loop.is_closed()


def test_a_machine_that_never_answers_times_out(fake_viam):
    fake = fake_viam(hang_moves=True)
    ctx, sdk, r = robot_on(fake, connection={"move_timeout_s": 0.5})
    try:
        with pytest.raises(MachineUnreachable, match="no answer from the machine within"):
            r.move_to(MoveViewpoint("m1", look_at((0.4, 0.1, 0.6), CUP), 0, 1.0))
        r.stop()                                                      # the machine itself is still there
        assert fake.count("hanging") == 1 and fake.count("arm_stop") == 1
    finally:
        ctx.__exit__(None, None, None)
    assert sdk.loop.is_closed()


def test_the_secure_fake_refuses_calls_without_its_token(fake_viam):
    fake = fake_viam(secure=True)
    cfg = parse_config(section(connection={"insecure": False}))      # TLS, but no API key
    with (pytest.raises(ViamConnectionError, match="an API key given if it needs one"),
          connect(fake.address, cfg.connection)):
        pass
    assert fake.count("refused_unauthenticated") >= 1 and fake.count("authenticate") == 0


def test_unreachable_address_is_a_clear_connection_error():
    cfg = parse_config(section())
    with (pytest.raises(ViamConnectionError, match="could not connect to the Viam machine at 127.0.0.1:9"),
          connect("127.0.0.1:9", cfg.connection)):
        pass


def test_credentials_come_from_the_environment_only():
    cfg = parse_config({}).connection
    with pytest.raises(ViamConnectionError, match="VIAM_API_KEY and VIAM_API_KEY_ID"):
        read_credentials(cfg, {})
    with pytest.raises(ViamConnectionError, match="set the environment variable VIAM_API_KEY_ID"):
        read_credentials(cfg, {"VIAM_API_KEY": "k"})
    with pytest.raises(ViamConnectionError, match="a UUID"):
        read_credentials(cfg, {"VIAM_API_KEY": "k", "VIAM_API_KEY_ID": "nope"})
    key_id = "3fa85f64-5717-4562-b3fc-2c963f66afa6"
    assert read_credentials(cfg, {"VIAM_API_KEY": "k", "VIAM_API_KEY_ID": key_id}) == ("k", key_id)
    assert read_credentials(parse_config({"connection": {"credentials": "none"}}).connection, {}) is None


@pytest.mark.parametrize("sect, match", [
    ({"cloud": {"units": "cm"}}, "ur5e.cloud.units must be m or mm"),
    ({"camra": "x"}, "unknown key.*camra"),
    ({"connection": {"insecure": True, "disable_webrtc": True}}, "cannot send an API key over an insecure"),
    ({"snap": {"enabled": True}}, "needs at least one entry"),
    ({"frames": {"camera_in_ee": {"orientation": [0, 0, 0, 2]}}}, "camera_in_ee.orientation"),
    ({"level": {"joint_index": "five"}}, "ur5e.level.joint_index must be an integer"),
    ({"frames": {"base_in_world": {"position": [0, 0]}}}, "must have 3 entries"),
])
def test_bad_sections_name_the_key(sect, match):
    with pytest.raises(UR5eConfigError, match=match):
        parse_config(sect)


def test_mount_default_matches_the_config_file():
    import yaml
    from ur5e_helpers import HERE

    own = yaml.safe_load((HERE.parents[2] / "configs" / "ur5e.yaml").read_text())["ur5e"]
    cfg = parse_config(own)
    assert cfg.frames.camera_in_ee.position == MOUNT_POS and cfg.arm == "arm-1" and cfg.motion.service == "builtin"
