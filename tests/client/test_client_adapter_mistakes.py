"""Each adapter mistake of issue 15's table gets a warning or an error naming the likely cause.

Live loopback server and the real client; the mistakes are made the way an adapter would make them.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from client_robots import ONE_CUP_YAML, BoxWorldRobot

from genmos.client import errors as CE
from genmos.client.client import GenMOSClient
from genmos.client.geometry import (
    camera_to_optical,
    look_at,
    quat_from_yaw_pitch,
    quat_xyzw_to_wxyz,
)
from genmos.client.loop import SearchLoop
from genmos.client.types import Box3D, Detection, MoveViewpoint, Pose

START = look_at((-1.2, -1.2, 1.0), (0.0, 0.0, 0.6))  # looks across the region, slightly down


def _cloud() -> np.ndarray:
    return BoxWorldRobot({}).cloud


def _codes(warnings) -> list[str]:
    return [w.split(":", 1)[0] for w in warnings]


@pytest.fixture()
def client(address):
    c = GenMOSClient(address, timeout=30.0)
    yield c
    c.reset()
    c.close()


@pytest.fixture()
def agent(client):
    client.create_agent("a", ONE_CUP_YAML)
    up = client.update_search_region("a", _cloud(), START)
    assert up.warnings == () and up.num_points_inside == up.num_points  # a correct adapter: no warning
    client.create_planner("a")
    return "a"


def test_a_correct_pose_and_detection_give_no_warning(client, agent):
    det = Detection("cup", 0.9, Box3D(Pose((0.0, 0.0, 0.6)), (0.2, 0.2, 0.2)))
    res = client.process_observation(agent, START, [det])
    assert res.warnings == () and res.num_labeled["cup"] > 0


def test_wxyz_quaternion_warns_camera_rolled(client, agent, caplog):
    q = quat_from_yaw_pitch(0.6, 0.0)  # level camera, yaw 34 deg
    wrong = Pose(START.position, quat_xyzw_to_wxyz(q))  # sent in the (w, x, y, z) order
    with caplog.at_level(logging.WARNING, logger="genmos.client"):
        res = client.process_observation(agent, wrong)
    assert "camera_rolled" in _codes(res.warnings)
    msg = next(w for w in res.warnings if w.startswith("camera_rolled"))
    assert "(w, x, y, z)" in msg and "quat_wxyz_to_xyzw" in msg
    assert any("camera_rolled" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="genmos.client"):
        again = client.process_observation(agent, wrong)
    assert again.warnings == res.warnings  # returned every time, logged at WARNING once
    rolled = [r for r in caplog.records if "camera_rolled" in r.getMessage()]
    assert rolled and all(r.levelno == logging.DEBUG for r in rolled)


def test_wxyz_quaternion_of_a_yaw_180_camera_drops_its_detection_with_a_warning(client, agent):
    # yaw 180 deg in (w, x, y, z) reads as the identity: no roll, but the camera now looks the other way
    pos = (1.2, 0.0, 0.8)
    q = quat_from_yaw_pitch(np.pi, 0.0)
    wrong = Pose(pos, quat_xyzw_to_wxyz(q))
    det = Detection("cup", 0.9, Box3D(Pose((0.2, 0.0, 0.8)), (0.2, 0.2, 0.2)))  # 1 m ahead of the real camera
    res = client.process_observation(agent, wrong, [det])
    assert res.num_labeled["cup"] == 0
    msg = next(w for w in res.warnings if w.startswith("detection_outside_frustum"))
    assert "'cup'" in msg and "behind the camera" in msg and "(w, x, y, z)" in msg
    ok = client.process_observation(agent, Pose(pos, q), [det])
    assert ok.warnings == () and ok.num_labeled["cup"] > 0


def test_optical_frame_pose_warns(client, agent):
    optical = camera_to_optical(START)  # what a ROS *_optical_frame TF gives
    up = client.update_search_region(agent, _cloud(), optical)
    res = client.process_observation(agent, optical)
    for warnings in (up.warnings, res.warnings):
        msg = next(w for w in warnings if w.startswith("camera_rolled"))
        assert "+z axis points sideways" in msg  # roll 90 deg + the camera's pitch
        assert "optical" in msg and "optical_to_camera" in msg


def test_camera_facing_away_from_the_region_warns(client, agent):
    away = look_at((-1.5, -1.5, 1.0), (-3.0, -3.0, 1.0))
    res = client.process_observation(agent, away)
    assert "camera_sees_no_region" in _codes(res.warnings)


def test_cloud_in_millimetres(client, agent):
    mm = _cloud() * 1000.0
    up = client.update_search_region(agent, mm)
    assert up.num_points == len(mm) and up.num_points_inside < 0.05 * len(mm)
    msg = next(w for w in up.warnings if w.startswith("cloud_outside_region"))
    assert "millimetres" in msg and f"{up.num_points_inside} of {len(mm)}" in msg


def test_cloud_in_a_wrong_frame_says_units_or_frame(client, agent):
    shifted = _cloud() + np.array([10.0, 0.0, 0.0], dtype=np.float32)
    up = client.update_search_region(agent, shifted)
    msg = next(w for w in up.warnings if w.startswith("cloud_outside_region"))
    assert "Units?" in msg and "Frame?" in msg


def test_box_detection_outside_the_frustum_says_how_far_off(client, agent):
    det = Detection("cup", 0.9, Box3D(Pose((-1.2, 1.2, 0.6)), (0.2, 0.2, 0.2)))  # 90 deg to the left
    res = client.process_observation(agent, START, [det])
    assert res.num_labeled["cup"] == 0
    msg = next(w for w in res.warnings if w.startswith("detection_outside_frustum"))
    assert "deg left" in msg and "half-angles are 30 deg" in msg and "frame mistake" in msg
    far = Detection("cup", 0.9, Box3D(Pose((1.5, 1.5, 0.3)), (0.2, 0.2, 0.2)))  # along the axis, 3.9 m away
    res = client.process_observation(agent, START, [far])
    assert "beyond the far plane" in next(w for w in res.warnings if w.startswith("detection_outside_frustum"))


def test_reach_box_outside_the_region_is_refused_at_create_agent(client):
    bad = ONE_CUP_YAML.replace(
        "view_graph: {num_nodes: 6,", "view_graph: {reach_min: [3.0, -1, 1.2], reach_max: [4.0, -1, 1.2], num_nodes: 6,"
    )
    with pytest.raises(CE.InvalidArgumentError, match="reach box .* does not meet the search region") as e:
        client.create_agent("r", bad)
    assert "reach_min / reach_max" in str(e.value)


def test_reach_box_checked_at_the_first_region_when_the_center_is_the_camera(client):
    cfg = ONE_CUP_YAML.replace("center: [0.0, 0.0, 0.8]", "center: null").replace(
        "view_graph: {num_nodes: 6,", "view_graph: {reach_min: [3.0, -1, 1.2], reach_max: [4.0, -1, 1.2], num_nodes: 6,"
    )
    client.create_agent("r", cfg)
    with pytest.raises(CE.InvalidArgumentError, match="camera position .* does not meet"):
        client.update_search_region("r", _cloud(), START)
    assert client.get_robot_belief  # the agent is still waiting for its region:
    with pytest.raises(CE.FailedPreconditionError, match="UpdateSearchRegion first"):
        client.create_planner("r")
    up = client.update_search_region("r", _cloud(), Pose((3.2, -1.0, 1.2)))  # a camera near the reach box
    assert up.created


def test_reach_box_in_an_obstacle_warns_and_the_loop_stops_stuck(address):
    # the reach box meets the region only inside the table: no view position is free
    cfg = ONE_CUP_YAML.replace(
        "view_graph: {num_nodes: 6,", "view_graph: {reach_min: [0.5, -0.5, 0.1], reach_max: [0.9, 0.1, 0.5], num_nodes: 6,"
    )
    robot = BoxWorldRobot({"cup": (1.2, 1.2, 0.2)}, start=START)
    with GenMOSClient(address, timeout=30.0) as c:
        res = SearchLoop(c, robot, "stuck", cfg, max_steps=20, stuck_after=3).run()
    assert res.reason == "stuck" and res.steps == 3
    assert res.detail.startswith("no_view_positions") and "inside inflated obstacles" in res.detail
    assert all("no_view_positions" in _codes(rec.warnings) for rec in res.history)


def test_octree_cube_smaller_than_the_region_is_refused(client):
    bad = ONE_CUP_YAML.replace("octree_size: 16, res: 0.2", "octree_size: 16, res: 0.1")
    with pytest.raises(CE.InvalidArgumentError, match=r"octree cube .* 1\.6 m per side\) is smaller than region_size") as e:
        client.create_agent("c", bad)
    assert "raise res to >= 0.2" in str(e.value) and "raise octree_size to 32" in str(e.value)


def test_ros_style_position_quaternion_pair(client, agent):
    pair = ((-1.2, -1.2, 1.0), (0.0, 0.0, 0.0, 1.0))
    assert client.process_observation(agent, pair).num_visible > 0
    assert Pose.of(pair) == Pose((-1.2, -1.2, 1.0)) == Pose(pair)
    with pytest.raises(ValueError, match=r"\(quaternion, position\)\?"):
        Pose((pair[1], pair[0]))
    with pytest.raises(ValueError, match=r"\(quaternion, position\)\? Pass \(position, quaternion\)"):
        client.process_observation(agent, (pair[1], pair[0]))
    with pytest.raises(ValueError, match=r"orientation \(x, y, z, w\) must be 4 numbers.*Euler angles"):
        Pose((0, 0, 1), (0.0, 0.3, 0.0))
    with pytest.raises(ValueError, match=r"7 numbers \[x, y, z, qx, qy, qz, qw\]"):
        client.process_observation(agent, [0, 0, 1, 0, 0, 1])
    ros = {"position": {"x": -1.2, "y": -1.2, "z": 1.0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
    assert Pose.of(ros) == Pose((-1.2, -1.2, 1.0))


def test_an_aborted_move_marks_its_node_unreachable(client, agent):
    client.process_observation(agent, START)
    a = client.plan_action(agent)
    for _ in range(10):  # looks in place (a Move to the robot's own node) are executed, not aborted
        if not isinstance(a, MoveViewpoint) or np.linalg.norm(np.subtract(a.goal.position, Pose.of(START).position)) > 1e-6:
            break
        client.process_observation(agent, a.goal, action_id=a.action_id, status="finished")
        a = client.plan_action(agent)
    assert isinstance(a, MoveViewpoint) and a.warnings == ()
    client.process_observation(agent, START, action_id=a.action_id, status="aborted")
    b = client.plan_action(agent)
    assert getattr(b, "node_id", None) != a.node_id
    msg = next(w for w in b.warnings if w.startswith("nodes_unreachable"))
    assert f"{a.node_id} at " in msg


def test_a_rail_reach_box_is_accepted_and_nodes_lie_on_it(client):
    rail = ONE_CUP_YAML.replace(
        "view_graph: {num_nodes: 6,", "view_graph: {reach_min: [-0.5, -1.2, 1.2], reach_max: [0.5, -1.2, 1.2], num_nodes: 3,"
    )
    client.create_agent("rail", rail)
    client.update_search_region("rail", _cloud(), Pose((0.0, -1.2, 1.2)))
    nodes = client.get_robot_belief("rail").graph_nodes
    assert len(nodes) >= 3
    assert np.allclose(nodes[:, 1], -1.2) and np.allclose(nodes[:, 2], 1.2, atol=1e-6)
    assert (np.abs(nodes[:, 0]) <= 0.5 + 1e-6).all()


def test_a_box_grazing_the_frustum_edge_is_not_blamed_on_frames(client, agent):
    # START looks from (-1.2, -1.2, 1.0) toward (0, 0, 0.6); a 0.3 m box whose centre is 0.2 m outside
    # the 30 deg half-angle: a corner is in the frustum, no frustum cell centre is in the box
    fwd = np.array([1.2, 1.2, -0.4]) / np.linalg.norm([1.2, 1.2, -0.4])
    left = np.array([-1.0, 1.0, 0.0]) / np.sqrt(2)
    center = np.array(START.position) + 1.2 * fwd + (1.2 * np.tan(np.radians(30)) + 0.2) * left
    det = Detection("cup", 0.9, Box3D(Pose(tuple(center)), (0.3, 0.3, 0.3)))
    res = client.process_observation(agent, START, [det])
    assert res.num_labeled["cup"] == 0
    msg = next(w for w in res.warnings if w.startswith("detection_outside_frustum"))
    assert "grazes the frustum's edge" in msg and "frame mistake" not in msg
