"""SearchLoop against a real loopback server with a fake (box-world) robot."""

from __future__ import annotations

import pytest
from client_robots import ONE_CUP_YAML, TWO_YAML, BoxWorldRobot

from genmos.client.client import GenMOSClient
from genmos.client.errors import NotFoundError
from genmos.client.loop import SearchLoop, StepRecord
from genmos.client.robot import Robot
from genmos.client.types import Detection, Find, MoveViewpoint, Observation


def _check_accounting(result, robot):
    assert result.steps == len(result.history)
    assert result.planning_time_s == pytest.approx(sum(r.plan_s for r in result.history))
    assert all(r.plan_s > 0 for r in result.history)
    assert result.update_time_s >= sum(r.update_s for r in result.history) > 0 or result.steps == 0
    finds = [r for r in result.history if isinstance(r.action, Find) and r.ok]
    assert result.false_finds == sum(len(set(r.action.object_ids) - set(r.confirmed)) for r in finds)
    assert robot.stopped == 1
    assert result.elapsed_s >= result.planning_time_s


def test_finds_a_visible_target(address):
    robot = BoxWorldRobot({"cup": (-0.2, -1.2, 0.9)})  # right in front of the start pose
    assert isinstance(robot, Robot)
    records = []
    with GenMOSClient(address) as client:
        loop = SearchLoop(client, robot, "loop1", ONE_CUP_YAML, planner={"num_sims": 60}, max_steps=15,
                          on_step=records.append)
        result = loop.run()
        with pytest.raises(NotFoundError):  # deleted at the end
            client.get_robot_belief("loop1")
    assert result.success and result.reason == "all_found" and result.found == ("cup",)
    assert records == result.history and all(isinstance(r, StepRecord) for r in records)
    assert isinstance(result.history[-1].action, Find) and result.history[-1].confirmed == ("cup",)
    assert loop.steps == result.steps and loop.planning_time_s == result.planning_time_s
    _check_accounting(result, robot)


def test_max_steps_and_keep_agent(address):
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0), "book": (6.0, 6.0, 6.0)})  # never visible
    with GenMOSClient(address) as client:
        result = SearchLoop(client, robot, "loop2", TWO_YAML, max_steps=4, keep_agent=True).run()
        rb = client.get_robot_belief("loop2")
        assert rb.state in ("planner_set", "done") and rb.action_in_flight == ""
        # the server saw the robot's moves: its pose is the last reached goal (the quaternion as
        # the server keeps it, normalized: equal to the last bit or two)
        moves = [r.action for r in result.history if isinstance(r.action, MoveViewpoint)]
        assert moves
        assert rb.camera_pose.position == pytest.approx(robot.pose.position, abs=1e-12)
        assert rb.camera_pose.orientation == pytest.approx(robot.pose.orientation, abs=1e-12)
        client.delete_agent("loop2")
    assert not result.success and result.reason == "max_steps" and result.steps == 4
    _check_accounting(result, robot)


def test_time_budget_with_a_custom_clock(address):
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0)})
    loop = None

    def clock():  # 10 simulated seconds per step; no wall-clock time in it
        return 10.0 * loop.steps

    with GenMOSClient(address) as client:
        loop = SearchLoop(client, robot, "loop3", ONE_CUP_YAML, max_steps=50, time_budget_s=25.0, clock=clock)
        result = loop.run()
    assert result.reason == "time_budget" and result.steps == 3
    assert result.elapsed_s == 30.0
    _check_accounting(result, robot)


def test_robot_failure_reports_aborted_and_stops(address):
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0)}, fail_moves_after=1)
    with GenMOSClient(address) as client:
        result = SearchLoop(client, robot, "loop4", ONE_CUP_YAML, max_steps=20, keep_agent=True).run()
        rb = client.get_robot_belief("loop4")
        assert rb.action_in_flight == ""  # the failed action was reported aborted
        assert client.plan_action("loop4").action_id  # the agent can plan again
        client.delete_agent("loop4")
    assert result.reason == "robot_failed" and not result.success
    assert result.history[-1].ok is False and isinstance(result.history[-1].action, MoveViewpoint)
    _check_accounting(result, robot)


def test_retry_failed_moves(address):
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0)}, fail_moves_after=0)
    with GenMOSClient(address) as client:
        result = SearchLoop(client, robot, "loop5", ONE_CUP_YAML, max_steps=20, retry_failed_moves=2).run()
    assert result.reason == "robot_failed"
    failed = [r for r in result.history if not r.ok]
    assert len(failed) == 3 and len(robot.moves) == 3


def test_server_error_cleans_up(address):
    robot = BoxWorldRobot({"cup": (0, 0, 0)})
    with GenMOSClient(address) as client:
        loop = SearchLoop(client, robot, "loop6", ONE_CUP_YAML, planner={"discount": 3.0})
        from genmos.client.errors import InvalidArgumentError

        with pytest.raises(InvalidArgumentError, match="discount"):
            loop.run()
        with pytest.raises(NotFoundError):
            client.get_robot_belief("loop6")
    assert robot.stopped == 1


def test_listen_follows_server_region_requests(server, address):
    srv, _ = server
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0)})
    calls = []
    original = robot.region_cloud
    robot.region_cloud = lambda: calls.append(1) or original()

    def on_step(rec):
        if rec.step == 1:
            srv.registry.request_region_update("loop7", "occupancy changed")
            assert loop.region_requested.wait(10)

    with GenMOSClient(address) as client:
        loop = SearchLoop(client, robot, "loop7", ONE_CUP_YAML, max_steps=3, on_step=on_step, listen=True)
        result = loop.run()
    assert result.reason == "max_steps"
    assert len(calls) == 2 and loop.region_updates == 2  # initial + the requested one
    assert _eventually(lambda: srv.registry.num_streams == 0)  # the loop closed its stream


def _eventually(pred, timeout=5.0):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("broken", ["observe_later", "camera_pose_first"])
def test_robot_exceptions_end_the_loop_cleanly(address, broken):
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0)})
    calls = {"observe": 0}
    original_observe, original_pose = robot.observe, robot.camera_pose

    def observe():
        calls["observe"] += 1
        if broken == "observe_later" and calls["observe"] == 3:
            raise RuntimeError("camera driver died")
        return original_observe()

    def camera_pose():
        if broken == "camera_pose_first":
            raise ConnectionError("localization lost")
        return original_pose()

    robot.observe, robot.camera_pose = observe, camera_pose
    with GenMOSClient(address) as client:
        loop = SearchLoop(client, robot, f"loop8-{broken}", ONE_CUP_YAML, max_steps=10, keep_agent=True)
        result = loop.run()
        assert result.reason == "robot_failed" and robot.stopped == 1
        if broken == "observe_later":
            assert result.steps == 2 and result.history[-1].ok is False
            rb = client.get_robot_belief(f"loop8-{broken}")
            assert rb.action_in_flight == ""  # reported aborted
        else:
            assert result.steps == 0
        client.delete_agent(f"loop8-{broken}")


def test_lost_pose_after_a_move_still_reports_the_action_aborted(address):
    """The robot loses its pose while reporting an executed move: the action is closed at its last pose."""
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0)})  # never visible: greedy moves first
    original_pose = robot.camera_pose

    def camera_pose():
        if robot.moves:
            raise ConnectionError("localization lost")
        return original_pose()

    robot.camera_pose = camera_pose
    with GenMOSClient(address) as client:
        result = SearchLoop(client, robot, "loop9", ONE_CUP_YAML, planner={"type": "greedy"}, max_steps=5,
                            keep_agent=True).run()
        rb = client.get_robot_belief("loop9")
        assert rb.action_in_flight == ""  # reported aborted at the last pose the robot gave
        assert client.plan_action("loop9").action_id
        client.delete_agent("loop9")
    assert result.reason == "robot_failed" and result.steps == 1 and robot.stopped == 1


def test_declined_move_reports_what_the_robot_sees_where_it_stopped(address):
    """A declined move is reported aborted with the robot's own observation, not an invented empty one."""
    robot = BoxWorldRobot({"cup": (5.0, 5.0, 5.0)}, fail_moves_after=0)
    original_observe = robot.observe
    observed = []

    def observe():
        observed.append(len(robot.moves))
        if robot.moves:  # after the failed move the robot sees the cup (label only)
            return Observation(detections=(Detection("cup", 0.9),))
        return original_observe()

    robot.observe = observe
    reports = []
    with GenMOSClient(address) as client:
        real = client.process_observation

        def spy(robot_id, pose, detections=(), **kw):
            reports.append((tuple(detections), kw.get("status"), kw.get("action_id")))
            return real(robot_id, pose, detections, **kw)

        client.process_observation = spy
        result = SearchLoop(client, robot, "loop10", ONE_CUP_YAML, planner={"type": "greedy"}, max_steps=5).run()
    assert result.reason == "robot_failed" and len(robot.moves) == 1
    assert observed == [0, 1]  # the first view, then a look where the failed move left it
    aborted = [r for r in reports if r[1] == "aborted"]
    assert len(aborted) == 1 and aborted[0][2] == result.history[-1].action.action_id
    assert aborted[0][0] == (Detection("cup", 0.9),)
