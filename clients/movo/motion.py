"""MOVO's actions over rosbridge: the MoveBase goal, torso and head trajectories, and stop.

Goals go through roslibpy's ROS 1 actionlib client (topics ``<action>/goal``, ``/cancel``,
``/status``, ``/result``). A goal succeeds only if it ends SUCCEEDED and, for
``control_msgs/FollowJointTrajectory``, its result's ``error_code`` is 0; any other end
(ABORTED, REJECTED, PREEMPTED, ...) or a timeout (the goal is then cancelled) is a failure,
logged with the server's status text.
"""

from __future__ import annotations

import logging
import time

import roslibpy
from roslibpy.ros1.actionlib import ActionClient, Goal, GoalStatus

from genmos.client.geometry import quat_from_yaw_pitch

from .connection import Connection
from .kinematics import JointGoal
from .settings import MovoSettings

log = logging.getLogger("genmos_clients.movo")

_STATUS_NAMES = {v: k for k, v in vars(GoalStatus).items() if not k.startswith("_") and isinstance(v, int)}


def duration_msg(s: float) -> dict:
    """Seconds -> a ROS duration dict."""
    return {"secs": int(s), "nsecs": round((s % 1) * 1e9)}


def trajectory_goal(joints: list[str], positions: list[float], seconds: float) -> dict:
    """A control_msgs/FollowJointTrajectoryGoal with one point reached after ``seconds`` (>= 0.5)."""
    return {
        "trajectory": {
            "header": {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": ""},
            "joint_names": list(joints),
            "points": [{"positions": [float(p) for p in positions], "velocities": [0.0] * len(joints),
                        "accelerations": [], "effort": [], "time_from_start": duration_msg(max(seconds, 0.5))}],
        },
        "path_tolerance": [], "goal_tolerance": [], "goal_time_tolerance": duration_msg(0.5),
    }


def move_base_goal(frame: str, x: float, y: float, yaw: float) -> dict:
    """A move_base_msgs/MoveBaseGoal. Stamp 0 means "the latest transform", so a clock offset
    between this machine and the robot cannot make move_base's TF lookup extrapolate."""
    return {"target_pose": {
        "header": {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": frame},
        "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": dict(zip("xyzw", quat_from_yaw_pitch(yaw, 0.0)))},
    }}


class Motion:
    """The base, torso and head action clients and the cmd_vel publisher on ``conn``."""

    def __init__(self, conn: Connection, settings: MovoSettings):
        self.conn, self.s = conn, settings
        self.base = conn.action_client(settings.move_base_action, "move_base_msgs/MoveBaseAction")
        self.torso = conn.action_client(settings.torso_action, "control_msgs/FollowJointTrajectoryAction")
        self.head = conn.action_client(settings.head_action, "control_msgs/FollowJointTrajectoryAction")
        self.cmd_vel = conn.publisher(settings.cmd_vel_topic, "geometry_msgs/Twist")
        self.active: list[Goal] = []

    def send(self, client: ActionClient, goal_msg: dict) -> Goal:
        goal = Goal(client, roslibpy.Message(goal_msg))
        goal.send()
        self.active.append(goal)
        return goal

    def wait(self, goal: Goal, what: str, timeout: float) -> bool:
        """True if ``goal`` SUCCEEDED (and, for trajectories, error_code 0) within ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not goal.wait_result.wait(0.05):
            self.conn.check(f"waiting for the {what} goal")
            if time.monotonic() > deadline:
                log.warning("%s goal timed out after %g s; cancelling it", what, timeout)
                goal.cancel()
                return False
        status = int((goal.status or {}).get("status", -1))
        text = (goal.status or {}).get("text", "")
        if status != GoalStatus.SUCCEEDED:
            log.warning("%s goal ended %s%s", what, _STATUS_NAMES.get(status, status), f": {text}" if text else "")
            return False
        code = (goal.result or {}).get("error_code", 0)
        if code:
            log.warning("%s trajectory failed: error_code %s %s", what, code, (goal.result or {}).get("error_string", ""))
            return False
        return True

    def wait_all(self, goals: list[tuple[Goal, str, float]]) -> bool:
        """Wait for every goal; on the first failure cancel the rest. True if all succeeded."""
        ok = all(self.wait(goal, what, timeout) for goal, what, timeout in goals)
        if not ok:
            for goal, _, _ in goals:
                if not goal.is_finished:
                    goal.cancel()
        self.active = [g for g in self.active if not g.is_finished]
        return ok

    def execute(self, q: JointGoal, start: tuple[float, float, float], move_base: bool) -> bool:
        """Send the base goal (if ``move_base``) and both trajectories, timed from ``start``
        (torso, pan, tilt) at the configured speeds, and wait for all of them."""
        s = self.s
        t_torso = abs(q.torso - start[0]) / s.torso_speed
        t_head = max(abs(q.pan - start[1]), abs(q.tilt - start[2])) / s.head_speed
        goals = []
        if move_base:
            goals.append((self.send(self.base, move_base_goal(s.world_frame, q.base_x, q.base_y, q.base_yaw)),
                          "move_base", s.base_timeout_s))
        goals.append((self.send(self.torso, trajectory_goal([s.torso_joint], [q.torso], t_torso)),
                      "torso", s.joint_timeout_s))
        goals.append((self.send(self.head, trajectory_goal([s.pan_joint, s.tilt_joint], [q.pan, q.tilt], t_head)),
                      "head", s.joint_timeout_s))
        return self.wait_all(goals)

    def head_to(self, pan: float, tilt: float, seconds: float, what: str = "head") -> bool:
        goal = self.send(self.head, trajectory_goal([self.s.pan_joint, self.s.tilt_joint], [pan, tilt], seconds))
        return self.wait_all([(goal, what, self.s.joint_timeout_s)])

    def stop(self) -> None:
        """Cancel every goal in flight and publish a zero Twist on cmd_vel (after waiting up to
        ``stop_reconnect_timeout_s`` for a dropped connection to come back)."""
        if not self.conn.connected and not self.conn.wait_reconnected(self.s.stop_reconnect_timeout_s):
            log.error("stop: rosbridge at %s is unreachable; the cancel and zero twist could not be "
                      "sent. Stop the robot with its runstop.", self.conn.url)
            return
        for goal in self.active:
            goal.cancel()
        self.active = []
        zero = {"x": 0.0, "y": 0.0, "z": 0.0}
        self.cmd_vel.publish(roslibpy.Message({"linear": zero, "angular": dict(zero)}))
        log.info("stop: cancelled goals and sent a zero twist on %s", self.s.cmd_vel_topic)
