"""Spot client conversions: depth back-projection, frames, optical -> camera, 2D box -> 3D box, moves."""

from __future__ import annotations

import numpy as np
import pytest
from bosdyn.api import geometry_pb2, image_pb2
from bosdyn.client import math_helpers
from bosdyn.client.frame_helpers import get_a_tform_b
from fake_spot import raycast, render, tform, to_proto
from genmos_clients.spot.cloud import (
    Intrinsics,
    backproject,
    crop_to_box,
    decode_depth,
    depth_cloud_in_world,
)
from genmos_clients.spot.detector import Detection2D, lift_detection
from genmos_clients.spot.frames import FrameError, camera_pose_from_image, snapshot_tform
from genmos_clients.spot.motion import Unreachable, build_move_command, plan_move
from genmos_clients.spot.settings import (
    BODY_DEPTH_SOURCES,
    DetectorSettings,
    MotionSettings,
    SettingsError,
    parse_settings,
)
from scipy.spatial.transform import Rotation

from genmos.client.geometry import OPTICAL_R_CAMERA, look_at, quat_to_matrix


def _snapshot(edges: dict) -> geometry_pb2.FrameTreeSnapshot:
    snap = geometry_pb2.FrameTreeSnapshot()
    for child, (parent, m) in edges.items():
        snap.child_to_parent_edge_map[child].CopyFrom(
            geometry_pb2.FrameTreeSnapshot.ParentEdge(parent_frame_name=parent, parent_tform_child=to_proto(m)))
    return snap


def _rand_tf(rng) -> np.ndarray:
    return tform(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-2, 2, 3))


def _depth_image(depth_m: np.ndarray, fx, cx, cy, frame="cam", snapshot=None, scale=1000.0, name="d"):
    rows, cols = depth_m.shape
    r = image_pb2.ImageResponse()
    r.source.name, r.source.cols, r.source.rows, r.source.depth_scale = name, cols, rows, scale
    r.source.image_type = image_pb2.ImageSource.IMAGE_TYPE_DEPTH
    k = r.source.pinhole.intrinsics
    k.focal_length.x, k.focal_length.y, k.principal_point.x, k.principal_point.y = fx, fx * 1.1, cx, cy
    raw = np.where(np.isfinite(depth_m), np.rint(depth_m * scale), 0).astype("<u2")
    img = r.shot.image
    img.rows, img.cols, img.format = rows, cols, image_pb2.Image.FORMAT_RAW
    img.pixel_format, img.data = image_pb2.Image.PIXEL_FORMAT_DEPTH_U16, raw.tobytes()
    r.shot.frame_name_image_sensor = frame
    if snapshot is not None:
        r.shot.transforms_snapshot.CopyFrom(snapshot)
    return r


# --- depth -----------------------------------------------------------------------------------
def test_backprojection_matches_a_per_pixel_reference():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 3.0, (7, 9))
    depth[2, 3] = np.nan
    depth[5, 1] = 0.1
    k = Intrinsics(fx=20.0, fy=22.0, cx=4.3, cy=3.1, cols=9, rows=7)
    ref = []
    for v in range(7):  # the pinhole model pixel by pixel
        for u in range(9):
            z = depth[v, u]
            if np.isfinite(z) and 0.2 <= z <= 2.5:
                ref.append(((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z))
    got = backproject(depth, k, min_depth=0.2, max_depth=2.5)
    np.testing.assert_allclose(got, np.array(ref), atol=1e-12)
    assert len(backproject(depth, k, stride=2)) == np.isfinite(depth[::2, ::2]).sum()


def test_decode_depth_scale_and_invalid_pixels():
    r = _depth_image(np.array([[1.0, 2.5], [np.nan, 0.75]]), 10, 0.5, 0.5, scale=1000.0)
    d = decode_depth(r)
    assert d.dtype == np.float32 and np.isnan(d[1, 0])
    np.testing.assert_allclose(d[[0, 0, 1], [0, 1, 1]], [1.0, 2.5, 0.75], atol=1e-6)
    r.shot.image.pixel_format = image_pb2.Image.PIXEL_FORMAT_RGB_U8
    with pytest.raises(ValueError, match="DEPTH_U16"):
        decode_depth(r)


def test_depth_cloud_in_world_uses_the_image_snapshot_and_sdk_convention():
    from bosdyn.client.image import depth_image_to_pointcloud

    rng = np.random.default_rng(1)
    world_tform_cam = _rand_tf(rng)
    snap = _snapshot({"body": ("", np.eye(4)), "vision": ("body", np.linalg.inv(_rand_tf(rng))),
                      "cam": ("body", world_tform_cam)})
    depth = rng.uniform(0.5, 2.0, (6, 8))
    r = _depth_image(depth, 12.0, 3.5, 2.5, snapshot=snap)
    pts = depth_cloud_in_world(r, "vision", 0.1, 5.0)
    sensor = depth_image_to_pointcloud(r)  # the SDK's own back-projection of the same image
    vision_tform_cam = snapshot_tform(snap, "vision", "cam")
    np.testing.assert_allclose(pts, sensor @ vision_tform_cam[:3, :3].T + vision_tform_cam[:3, 3], atol=1e-9)
    inside = crop_to_box(pts, pts.min(0) + 0.1, pts.max(0))
    assert inside.dtype == np.float32 and 0 < len(inside) < len(pts)


# --- frames ----------------------------------------------------------------------------------
def test_snapshot_tform_matches_the_sdk_and_names_unknown_frames():
    rng = np.random.default_rng(2)
    a, b, c = _rand_tf(rng), _rand_tf(rng), _rand_tf(rng)
    snap = _snapshot({"body": ("", np.eye(4)), "vision": ("body", a), "hand": ("body", b), "sensor": ("hand", c)})
    got = snapshot_tform(snap, "vision", "sensor")
    np.testing.assert_allclose(got, np.linalg.inv(a) @ b @ c, atol=1e-9)
    sdk = get_a_tform_b(snap, "vision", "sensor")
    np.testing.assert_allclose(got[:3, 3], [sdk.x, sdk.y, sdk.z], atol=1e-9)
    with pytest.raises(FrameError, match="mystery"):
        snapshot_tform(snap, "vision", "mystery")


def test_camera_pose_from_image_turns_the_optical_frame_x_forward():
    # optical sensor at (1, 2, 1.5) looking along world +y, image "down" = world -z
    world_R_optical = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # x right, y down, z forward
    snap = _snapshot({"vision": ("", np.eye(4)), "hand_color_image_sensor": ("vision", tform(world_R_optical, [1, 2, 1.5]))})
    r = _depth_image(np.ones((2, 2)), 10, 0.5, 0.5, frame="hand_color_image_sensor", snapshot=snap)
    pose = camera_pose_from_image(r, "vision")
    R = quat_to_matrix(pose.orientation)
    np.testing.assert_allclose(pose.position, (1, 2, 1.5))
    np.testing.assert_allclose(R[:, 0], [0, 1, 0], atol=1e-9)  # GenMOS camera +x = optical +z
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-9)  # camera up = optical -y
    np.testing.assert_allclose(R, world_R_optical @ OPTICAL_R_CAMERA, atol=1e-9)


# --- 2D box -> 3D box ----------------------------------------------------------------------------
def _scene_depth():
    """A 0.2 m cube 1.5 m in front of an optical camera at the origin, a wall 3 m behind it."""
    from fake_spot import Box, World

    world = World([Box("wall", (-5, -5, 3.0), (5, 5, 3.1), (0, 0, 0)),
                   Box("cube", (0.1, -0.1, 1.5), (0.3, 0.1, 1.7), (0, 0, 0))], "cube", "cube")
    fx, cols, rows = 40.0, 48, 36
    depth, ids = render(np.eye(4), fx, (cols - 1) / 2, (rows - 1) / 2, cols, rows, world)
    return world, depth, ids, fx, cols, rows


def test_box_lifting_uses_the_median_depth_and_robust_extents():
    _, depth, ids, fx, cols, rows = _scene_depth()
    snap = _snapshot({"vision": ("", np.eye(4)), "cam": ("vision", tform(np.eye(3), [0, 0, 0]))})
    d = _depth_image(depth, fx, (cols - 1) / 2, (rows - 1) / 2, frame="cam", snapshot=snap)
    d.source.pinhole.intrinsics.focal_length.y = fx
    vs, us = np.nonzero(ids == 1)
    box = (us.min() - 2, vs.min() - 2, us.max() + 2, vs.max() + 2)  # a loose box: some wall pixels inside
    det = Detection2D("cube", 0.8, box, d, "cam", snap)
    s = DetectorSettings(box_percentiles=(0.0, 100.0), depth_band_m=0.3)
    out = lift_detection(det, "cube", d, "vision", s)
    assert out.label == "cube" and out.score == pytest.approx(0.8)
    c, size = np.array(out.box.center.position), np.array(out.box.size)
    lo, hi = c - size / 2, c + size / 2
    assert 1.49 <= lo[2] and hi[2] <= 1.71  # the cube's visible faces; the wall at 3 m is excluded
    np.testing.assert_allclose(c[:2], [0.2, 0.0], atol=0.03)
    np.testing.assert_allclose(size[:2], [0.2, 0.2], atol=0.06)
    # label-only: no depth image, or a depth image in another optical frame
    assert lift_detection(det, "cube", None, "vision", s).box is None
    d.shot.frame_name_image_sensor = "other_cam"
    assert lift_detection(det, "cube", d, "vision", s).box is None


def test_box_lifting_maps_color_pixels_to_depth_pixels_by_intrinsics():
    _, depth, ids, fx, cols, rows = _scene_depth()
    snap = _snapshot({"vision": ("", np.eye(4)), "cam": ("vision", np.eye(4))})
    d = _depth_image(depth, fx, (cols - 1) / 2, (rows - 1) / 2, frame="cam", snapshot=snap)
    d.source.pinhole.intrinsics.focal_length.y = fx
    color = image_pb2.ImageResponse()  # the same camera at twice the resolution
    color.shot.image.cols, color.shot.image.rows = 2 * cols, 2 * rows
    k = color.source.pinhole.intrinsics
    k.focal_length.x = k.focal_length.y = 2 * fx
    k.principal_point.x, k.principal_point.y = 2 * (cols - 1) / 2, 2 * (rows - 1) / 2
    vs, us = np.nonzero(ids == 1)
    box = tuple(float(v) for v in (2 * us.min(), 2 * vs.min(), 2 * us.max(), 2 * vs.max()))
    out = lift_detection(Detection2D("cube", 1.0, box, color, "cam", snap), "cube", d, "vision",
                         DetectorSettings(box_percentiles=(0.0, 100.0)))
    np.testing.assert_allclose(out.box.center.position, [0.2, 0.0, 1.55], atol=0.03)  # visible faces


def test_a_detection_in_an_unknown_frame_raises_frame_error():
    snap = _snapshot({"vision": ("", np.eye(4)), "cam": ("vision", np.eye(4))})
    d = _depth_image(np.ones((4, 4)), 4.0, 1.5, 1.5, frame="cam", snapshot=snap)
    with pytest.raises(FrameError, match="mystery_camera"):
        lift_detection(Detection2D("cube", 1.0, (0, 0, 3, 3), d, "mystery_camera", snap), "cube", d, "vision",
                       DetectorSettings())


def test_fake_raycast_hits_the_nearest_box():
    from fake_spot import Box, World

    w = World([Box("a", (1, -1, -1), (2, 1, 1), (0, 0, 0)), Box("b", (3, -1, -1), (4, 1, 1), (0, 0, 0))], "a", "a")
    t, ids = raycast(np.zeros(3), np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0.9, 0]]), w)
    assert t[0] == pytest.approx(1.0) and ids[0] == 0 and ids[1] == -1 and ids[2] == 0


# --- moves -------------------------------------------------------------------------------------
def test_plan_move_stands_behind_the_goal_and_commands_the_hand_qw_first():
    m = MotionSettings()
    hand_tform_sensor = tform(OPTICAL_R_CAMERA.T, [0.02, 0.0, 0.03])
    goal = look_at((2.0, 1.0, 1.0), (3.0, 2.0, 0.5))
    plan = plan_move(goal, hand_tform_sensor, tform(np.eye(3), [0, 0, 0.5]), m)
    heading = np.arctan2(1.0, 1.0)
    assert plan.heading == pytest.approx(heading)
    hand = plan.world_tform_hand[:3, 3]
    np.testing.assert_allclose([plan.body_x, plan.body_y],
                               hand[:2] - m.stand_distance_m * np.array([np.cos(heading), np.sin(heading)]))
    # the hand pose puts the sensor (optical) at the camera goal
    sensor = plan.world_tform_hand @ hand_tform_sensor
    np.testing.assert_allclose(sensor[:3, 3], goal.position, atol=1e-9)
    np.testing.assert_allclose(sensor[:3, :3] @ OPTICAL_R_CAMERA, quat_to_matrix(goal.orientation), atol=1e-9)
    cmd = build_move_command(plan, "vision", m)
    arm = cmd.synchronized_command.arm_command.arm_cartesian_command
    assert arm.root_frame_name == "vision"
    sent = math_helpers.SE3Pose.from_proto(arm.pose_trajectory_in_task.points[-1].pose).to_matrix()
    np.testing.assert_allclose(sent, plan.world_tform_hand, atol=1e-9)
    se2 = cmd.synchronized_command.mobility_command.se2_trajectory_request
    assert se2.se2_frame_name == "vision"
    assert se2.trajectory.points[-1].pose.angle == pytest.approx(heading)
    # the hand trajectory lasts as long as the walk at the speed limits (the arm arrives with the body)
    t = arm.pose_trajectory_in_task.points[-1].time_since_reference
    walk = np.hypot(plan.body_x, plan.body_y)
    assert plan.walk_distance == pytest.approx(walk)
    assert t.seconds + t.nanos * 1e-9 == pytest.approx(walk / m.max_linear_speed + heading / m.max_angular_speed)


def test_plan_move_refuses_goals_out_of_reach():
    m = MotionSettings()
    hts = tform(OPTICAL_R_CAMERA.T, [0.0, 0.0, 0.0])
    body = tform(np.eye(3), [0, 0, 0.5])
    with pytest.raises(Unreachable, match="from the shoulder"):
        plan_move(look_at((1.0, 0.0, 2.6), (2.0, 0.0, 2.6)), hts, body, m)  # 2.6 m high
    with pytest.raises(Unreachable, match="max_walk_m"):
        plan_move(look_at((20.0, 0.0, 1.0), (21.0, 0.0, 1.0)), hts, body, m)


# --- settings ----------------------------------------------------------------------------------
def test_settings_defaults_are_the_sdk_names_and_errors_name_the_key():
    s = parse_settings({"detector": {"service": "yolo", "model": "m"}})
    assert (s.port, s.ca_cert, s.world_frame) == (443, None, "vision")
    assert s.hand.color_source == "hand_color_image" and s.hand.depth_source == "hand_depth_in_hand_color_frame"
    assert s.cloud.body_depth_sources == BODY_DEPTH_SOURCES
    with pytest.raises(SettingsError, match=r"spot\.motion: unknown key\(s\) \['arm_reach'\]"):
        parse_settings({"motion": {"arm_reach": 1.0}, "detector": {"type": "none"}})
    with pytest.raises(SettingsError, match="spot.motion.arm_reach_m must be > 0"):
        parse_settings({"motion": {"arm_reach_m": 0}, "detector": {"type": "none"}})
    with pytest.raises(SettingsError, match="needs `service`"):
        parse_settings({})
    with pytest.raises(SettingsError, match="spot.power_on must be true or false"):
        parse_settings({"power_on": "yes", "detector": {"type": "none"}})


def test_the_shipped_config_has_every_spot_setting_and_they_parse():
    import dataclasses
    from pathlib import Path

    from genmos_clients.spot.settings import SpotSettings

    from genmos.client.runner import split_config

    text = (Path(__file__).resolve().parents[3] / "configs" / "spot.yaml").read_text()
    _, own = split_config(text, "spot")
    s = parse_settings(own)
    assert set(own) == {f.name for f in dataclasses.fields(SpotSettings)}  # every key is shown
    for sub in ("hand", "cloud", "detector", "motion"):
        assert set(own[sub]) == {f.name for f in dataclasses.fields(getattr(s, sub))}
    assert s == dataclasses.replace(parse_settings({"detector": {"service": "object-detector",
                                                                 "model": "genmos-objects"}}), robot_id="spot")


def test_world_object_to_2d_detection_label_confidence_and_fallback_frame():
    from bosdyn.api import world_object_pb2
    from genmos_clients.spot.detector import _from_world_object
    from google.protobuf import wrappers_pb2

    snap = _snapshot({"vision": ("", np.eye(4)), "hand_color_image_sensor": ("vision", np.eye(4))})
    depth = _depth_image(np.ones((4, 4)), 4.0, 1.5, 1.5, frame="hand_color_image_sensor", snapshot=snap)
    obj = world_object_pb2.WorldObject(name="obj 3_label_toy_cat")
    for u, v in ((5, 7), (20, 7), (20, 30), (5, 30)):
        obj.image_properties.coordinates.vertexes.add(x=u, y=v)
    obj.additional_properties.Pack(wrappers_pb2.FloatValue(value=0.7))
    det = _from_world_object(obj, None, "detections", fallback=depth)  # the bridge sent no image back
    assert (det.label, det.box, det.frame_name) == ("toy_cat", (5, 7, 20, 30), "hand_color_image_sensor")
    assert det.score == pytest.approx(0.7) and det.image is None and det.snapshot == snap
    obj.name, obj.image_properties.frame_name_image_coordinates = "cat", "elsewhere"
    obj.ClearField("additional_properties")
    det = _from_world_object(obj, None, "detections", fallback=depth)
    assert (det.label, det.score, det.frame_name) == ("cat", 1.0, "elsewhere")
    with pytest.raises(FrameError, match="elsewhere"):
        lift_detection(det, "cat", depth, "vision", DetectorSettings())
