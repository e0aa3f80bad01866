"""``MovoRobot``: the :class:`genmos.client.robot.Robot` protocol over rosbridge with roslibpy.

One websocket to ``rosbridge_server`` (ROS 1). Subscriptions: ``/tf`` and ``/tf_static``
(tf2_msgs/TFMessage, composed here, no tf2_web_republisher needed), optionally a
geometry_msgs/PoseStamped camera pose topic, the sensor_msgs/PointCloud2 cloud topic
(throttled by rosbridge) and the vision_msgs/Detection3DArray detections topic. Actions
(actionlib over rosbridge topics ``<action>/goal|cancel|status|feedback|result``):
move_base_msgs/MoveBase for the base, control_msgs/FollowJointTrajectory for the torso
and the head. Publishes geometry_msgs/Twist (stop) and std_msgs/String (speech).

Failure contract: ``move_to`` returns False when a goal ends in any state but SUCCEEDED
(ABORTED, REJECTED, PREEMPTED, ...), a trajectory reports a nonzero ``error_code``, or a
goal times out (then it is cancelled). A lost rosbridge connection makes every later call
raise :class:`RosbridgeConnectionLost` (the search loop then stops the robot and ends);
``stop()`` waits briefly for roslibpy's reconnection so the cancel and the zero twist reach
the robot.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Self

import numpy as np
import roslibpy
from roslibpy.core import RosTimeoutError
from roslibpy.ros1.actionlib import ActionClient, Goal, GoalStatus

from genmos.client.geometry import optical_to_camera, quat_from_yaw_pitch, yaw_pitch_from_quat
from genmos.client.types import Find, MoveViewpoint, Observation, Pose

from . import kinematics
from .cloud import crop_to_box, decode_points
from .detections import to_world
from .settings import MovoSettings
from .tf import (
    TFBuffer,
    TransformError,
    matrix_to_pose,
    pose_msg_to_matrix,
    strip_frame,
    transform_points,
)

log = logging.getLogger("genmos_clients.movo")

_STATUS_NAMES = {v: k for k, v in vars(GoalStatus).items() if not k.startswith("_") and isinstance(v, int)}


class RosbridgeUnreachable(ConnectionError):
    """No websocket connection to rosbridge could be made."""


class RosbridgeConnectionLost(ConnectionError):
    """The rosbridge connection dropped during the search."""


class _Latest:
    """The latest message of a topic, with a counter to wait for a newer one."""

    def __init__(self):
        self._cond = threading.Condition()
        self.msg = None
        self.count = 0

    def put(self, msg) -> None:
        with self._cond:
            self.msg, self.count = msg, self.count + 1
            self._cond.notify_all()

    def wait_newer(self, count: int, timeout: float, alive=lambda: True):
        """The first message after ``count`` arrived, or None after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.count <= count:
                left = deadline - time.monotonic()
                if left <= 0 or not alive():
                    return None
                self._cond.wait(min(left, 0.1))
            return self.msg


def _duration(s: float) -> dict:
    return {"secs": int(s), "nsecs": round((s % 1) * 1e9)}


class MovoRobot:
    """A connected MOVO. ``url``: rosbridge websocket (``ws://HOST:9090``). ``region``:
    (center or None, size) of the search region, world m, to crop clouds to (None: no crop;
    a None center is the camera position at the first ``region_cloud``)."""

    def __init__(self, settings: MovoSettings, url: str, region=None):
        self.s = settings
        self.url = url
        self.region = region
        self.tf = TFBuffer()
        self._clouds = _Latest()
        self._detections = _Latest()
        self._poses = _Latest()
        self._joint_msgs = _Latest()
        self._joints_seen = 0  # joint state messages older than the last move
        self._lost = threading.Event()
        self._closing = False
        self._active: list[Goal] = []
        self._crop = None
        self.ros = None

    # --- connection ------------------------------------------------------------------------
    def connect(self) -> Self:
        s = self.s
        self.ros = roslibpy.Ros(self.url, transport=s.transport)
        try:
            self.ros.run(timeout=s.connect_timeout_s)
        except RosTimeoutError:
            self._shutdown_transport()
            raise RosbridgeUnreachable(
                f"cannot reach rosbridge at {self.url} within {s.connect_timeout_s:g} s: is "
                "rosbridge_server running there (roslaunch rosbridge_server rosbridge_websocket.launch) "
                "and the port open?") from None
        self.ros.on("close", self._on_close)
        log.info("connected to rosbridge at %s", self.url)
        try:
            self._setup()
        except BaseException:
            self.close()
            raise
        return self

    def _setup(self) -> None:
        s = self.s
        self._topics = []

        def sub(name, typ, cb, **kw):
            t = roslibpy.Topic(self.ros, name, typ, **kw)
            t.subscribe(cb)
            self._topics.append(t)

        sub(s.tf_topic, "tf2_msgs/TFMessage", self.tf.ingest)
        sub(s.tf_static_topic, "tf2_msgs/TFMessage", self.tf.ingest)
        sub(s.cloud_topic, "sensor_msgs/PointCloud2", self._clouds.put,
            throttle_rate=s.cloud_throttle_ms, queue_length=1)
        sub(s.detections_topic, "vision_msgs/Detection3DArray", self._detections.put)
        if s.camera_pose_topic:
            sub(s.camera_pose_topic, "geometry_msgs/PoseStamped", self._poses.put)
        if s.joint_states_topic:
            sub(s.joint_states_topic, "sensor_msgs/JointState", self._joint_msgs.put, throttle_rate=200, queue_length=1)
        self.cmd_vel = roslibpy.Topic(self.ros, s.cmd_vel_topic, "geometry_msgs/Twist")
        self.cmd_vel.advertise()
        self.speech = None
        if s.find_signal == "speech":
            self.speech = roslibpy.Topic(self.ros, s.speech_topic, "std_msgs/String")
            self.speech.advertise()
        self._warn_missing_topics()
        self.base = self._action_client(s.move_base_action, "move_base_msgs/MoveBaseAction")
        self.torso = self._action_client(s.torso_action, "control_msgs/FollowJointTrajectoryAction")
        self.head = self._action_client(s.head_action, "control_msgs/FollowJointTrajectoryAction")

    def _warn_missing_topics(self) -> None:
        """Warn about input topics nobody publishes (asks rosapi, which rosbridge's launch file starts)."""
        try:
            known = set(self.ros.get_topics())
        except Exception as e:  # noqa: BLE001 - rosapi is optional; the subscriptions still work
            log.debug("rosapi topic list unavailable: %s", e)
            return
        for t in self._topics:
            if t.name not in known and t.name != self.s.tf_static_topic:
                log.warning("topic %s (%s) is not published on the robot (rosapi/topics): check the "
                            "movo: section of the config", t.name, t.message_type)

    def _action_client(self, name: str, action_type: str) -> ActionClient:
        try:
            return ActionClient(self.ros, name, action_type)
        except RosTimeoutError:
            raise ConnectionError(
                f"action server {name} ({action_type}) sent no status within 3 s: is it running? "
                "(set its name in the config's movo: section)") from None

    def _on_close(self, *_):
        if not self._closing and not self._lost.is_set():
            log.error("rosbridge connection to %s lost", self.url)
            self._lost.set()

    def _alive(self) -> bool:
        return not self._lost.is_set() and not self._closing

    def _check(self, what: str) -> None:
        if self._closing:
            raise RosbridgeConnectionLost(f"the rosbridge connection to {self.url} was closed ({what})")
        if self._lost.is_set():
            raise RosbridgeConnectionLost(f"rosbridge connection to {self.url} lost ({what})")

    def close(self) -> None:
        """Unsubscribe, withdraw the action clients and close the websocket and its event loop."""
        if self.ros is None:
            return
        self._closing = True
        try:
            if self.ros.is_connected:
                for t in getattr(self, "_topics", []):
                    t.unsubscribe()
                for c in (getattr(self, "base", None), getattr(self, "torso", None), getattr(self, "head", None)):
                    if c is not None:
                        c.dispose()
                closed = threading.Event()
                self.ros.on("close", lambda *_: closed.set())
                self.ros.close()
                closed.wait(2.0)  # let the close handshake finish before the event loop stops
        except Exception as e:  # noqa: BLE001 - closing is best effort
            log.warning("closing the rosbridge connection: %s", e)
        self._shutdown_transport()

    def _shutdown_transport(self) -> None:
        self.ros.terminate()  # stops roslibpy's event loop: no reconnect attempts after this

    def __enter__(self) -> Self:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- frames ------------------------------------------------------------------------------
    def _lookup(self, target: str, source: str) -> np.ndarray:
        """``target_tform_source``, waiting up to tf_timeout_s for TF to connect them."""
        deadline = time.monotonic() + self.s.tf_timeout_s
        while True:
            self._check(f"looking up TF {target} <- {source}")
            n = self.tf.updates
            try:
                return self.tf.lookup(target, source)
            except TransformError:
                if time.monotonic() >= deadline:
                    raise
            self.tf.wait_for_update(n, min(0.2, max(0.0, deadline - time.monotonic())))

    def camera_pose(self) -> Pose:
        s = self.s
        self._check("camera_pose")
        if s.camera_pose_topic:
            msg = self._poses.msg or self._poses.wait_newer(0, s.tf_timeout_s, self._alive)
            if msg is None:
                self._check("camera_pose")
                raise TimeoutError(f"no geometry_msgs/PoseStamped on {s.camera_pose_topic} within {s.tf_timeout_s:g} s")
            frame = strip_frame(msg["header"]["frame_id"]) or s.world_frame
            m = self._lookup(s.world_frame, frame) @ pose_msg_to_matrix(msg["pose"])
        else:
            m = self._lookup(s.world_frame, s.camera_frame)
        pose = matrix_to_pose(m)
        return optical_to_camera(pose) if s.camera_frame_is_optical else pose

    def _base_pose(self) -> tuple[float, float, float] | None:
        """(x, y, yaw) of ``base_frame`` in the world frame, or None if TF does not connect them."""
        try:
            m = self._lookup(self.s.world_frame, self.s.base_frame)
        except TransformError:
            return None
        return float(m[0, 3]), float(m[1, 3]), float(np.arctan2(m[1, 0], m[0, 0]))

    # --- perception ---------------------------------------------------------------------------
    def _fresh_cloud(self) -> np.ndarray:
        s = self.s
        msg = self._clouds.wait_newer(self._clouds.count, s.cloud_timeout_s, self._alive)
        self._check("waiting for a point cloud")
        if msg is None:
            raise TimeoutError(f"no sensor_msgs/PointCloud2 on {s.cloud_topic} within {s.cloud_timeout_s:g} s")
        pts = decode_points(msg)
        frame = strip_frame(msg["header"]["frame_id"])
        world = transform_points(self._lookup(s.world_frame, frame), pts)
        if self.region is not None:
            if self._crop is None:
                center, size = self.region
                c = np.asarray(center if center is not None else self.camera_pose().position, dtype=np.float64)
                half = np.asarray(size, dtype=np.float64) / 2
                self._crop = (c - half, c + half)
            world = crop_to_box(world, *self._crop)
        return world.astype(np.float32)

    def region_cloud(self) -> np.ndarray:
        cloud = self._fresh_cloud()
        log.info("region cloud: %d points in the search region", len(cloud))
        return cloud

    def _fresh_detections(self):
        s = self.s
        msg = self._detections.wait_newer(self._detections.count, s.detection_timeout_s, self._alive)
        self._check("waiting for detections")
        if msg is None:
            log.info("no Detection3DArray on %s within %g s: nothing detected", s.detections_topic,
                     s.detection_timeout_s)
            return ()
        return to_world(msg, self.tf, s.world_frame, s.detection_labels, s.min_score)

    def observe(self) -> Observation:
        dets = self._fresh_detections()
        cloud = self._fresh_cloud() if self.s.observe_cloud else None
        return Observation(detections=dets, cloud=cloud)

    # --- motion -----------------------------------------------------------------------------
    def _trajectory(self, joints: list[str], positions: list[float], seconds: float) -> dict:
        return {
            "trajectory": {
                "header": {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": ""},
                "joint_names": joints,
                "points": [{"positions": positions, "velocities": [0.0] * len(joints), "accelerations": [],
                            "effort": [], "time_from_start": _duration(max(seconds, 0.5))}],
            },
            "path_tolerance": [], "goal_tolerance": [], "goal_time_tolerance": _duration(0.5),
        }

    def _send(self, client: ActionClient, goal_msg: dict) -> Goal:
        goal = Goal(client, roslibpy.Message(goal_msg))
        goal.send()
        self._active.append(goal)
        return goal

    def _wait(self, goal: Goal, what: str, timeout: float) -> bool:
        """True if ``goal`` SUCCEEDED (and, for trajectories, error_code 0) within ``timeout``."""
        deadline = time.monotonic() + timeout
        while not goal.wait_result.wait(0.05):
            self._check(f"waiting for the {what} goal")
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

    def _wait_all(self, goals: list[tuple[Goal, str, float]]) -> bool:
        ok = True
        for goal, what, timeout in goals:
            if not self._wait(goal, what, timeout):
                ok = False
                break
        if not ok:
            for goal, _, _ in goals:
                if not goal.is_finished:
                    goal.cancel()
        self._active = [g for g in self._active if not g.is_finished]
        return ok

    def _joint_state(self) -> tuple[float, float, float] | None:
        """Current (torso, pan, tilt): from a ``joint_states_topic`` message newer than the last
        move that names all three, else the last commanded values (None before the first move)."""
        msg = self._joint_msgs.msg
        if msg is not None and self._joint_msgs.count > self._joints_seen:
            pos = dict(zip(msg.get("name") or [], msg.get("position") or []))
            names = (self.s.torso_joint, self.s.pan_joint, self.s.tilt_joint)
            if all(n in pos for n in names):
                return tuple(float(pos[n]) for n in names)
        return getattr(self, "_last_joints", None)

    def move_to(self, action: MoveViewpoint) -> bool:
        s, k = self.s, self.s.kinematics
        self._check("move_to")
        base_now = self._base_pose()
        q, expected = kinematics.solve(k, action.goal, base_now[2] if base_now else 0.0, s.turn_base_beyond_rad,
                                       s.base_reach_min, s.base_reach_max)
        log.info("move to node %d: base (%.2f, %.2f, yaw %.2f), torso %.3f m, pan %.2f, tilt %.2f rad; "
                 "camera at %s", action.node_id, q.base_x, q.base_y, q.base_yaw, q.torso, q.pan, q.tilt,
                 tuple(round(v, 3) for v in expected.position))
        prev = self._joint_state()
        if prev is None:  # unknown start: time the trajectories for the longest possible motion
            prev = (k.torso_limits[0] if q.torso - k.torso_limits[0] > k.torso_limits[1] - q.torso else k.torso_limits[1],
                    k.pan_limits[0] if q.pan - k.pan_limits[0] > k.pan_limits[1] - q.pan else k.pan_limits[1],
                    k.tilt_limits[0] if q.tilt - k.tilt_limits[0] > k.tilt_limits[1] - q.tilt else k.tilt_limits[1])
        base_goal = {"target_pose": {
            # stamp 0: "the latest transform", so a clock offset between this machine and the robot
            # cannot make move_base's TF lookup extrapolate
            "header": {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": s.world_frame},
            "pose": {"position": {"x": q.base_x, "y": q.base_y, "z": 0.0},
                     "orientation": dict(zip("xyzw", quat_from_yaw_pitch(q.base_yaw, 0.0)))}}}
        t_torso = abs(q.torso - prev[0]) / s.torso_speed
        t_head = max(abs(q.pan - prev[1]), abs(q.tilt - prev[2])) / s.head_speed
        base_stays = base_now is not None and math.hypot(q.base_x - base_now[0], q.base_y - base_now[1]) <= \
            s.base_skip_m and abs(kinematics.wrap(q.base_yaw - base_now[2])) <= s.base_skip_rad
        goals = [] if base_stays else [(self._send(self.base, base_goal), "move_base", s.base_timeout_s)]
        goals += [
            (self._send(self.torso, self._trajectory([s.torso_joint], [q.torso], t_torso)), "torso", s.joint_timeout_s),
            (self._send(self.head, self._trajectory([s.pan_joint, s.tilt_joint], [q.pan, q.tilt], t_head)),
             "head", s.joint_timeout_s),
        ]
        if not self._wait_all(goals):
            return False
        self._last_joints = (q.torso, q.pan, q.tilt)
        self._joints_seen = self._joint_msgs.count
        # the pose actually reached: TF after the motion (two fresh messages so every edge updated)
        n = self.tf.updates
        self.tf.wait_for_update(n + 1, s.tf_timeout_s)
        reached = self.camera_pose()
        err = float(np.linalg.norm(np.subtract(reached.position, action.goal.position)))
        yaw_g, pitch_g = yaw_pitch_from_quat(action.goal.orientation)
        yaw_r, pitch_r = yaw_pitch_from_quat(reached.orientation)
        log.info("reached camera %s (%.3f m from the goal; yaw %.2f vs %.2f, pitch %.2f vs %.2f)",
                 tuple(round(v, 3) for v in reached.position), err, yaw_r, yaw_g, pitch_r, pitch_g)
        return True

    def signal_find(self, action: Find) -> list[str]:
        s = self.s
        self._check("signal_find")
        ids = ", ".join(action.object_ids)
        if s.find_signal == "speech":
            self.speech.publish(roslibpy.Message({"data": s.speech_text.format(ids=ids)}))
        elif s.find_signal == "nod":
            _, pan, tilt = self._joint_state() or (0.0, 0.0, 0.0)
            for t in (tilt + s.nod_rad * s.kinematics.tilt_sign, tilt):  # look down, then back
                g = self._send(self.head, self._trajectory([s.pan_joint, s.tilt_joint], [pan, t], s.nod_rad / s.head_speed))
                self._wait_all([(g, "nod", s.joint_timeout_s)])
        log.info("signalled find of %s", ids)
        if s.confirm_find == "declared":
            return list(action.object_ids)
        seen = {d.label for d in self._fresh_detections()}
        return [oid for oid in action.object_ids if oid in seen]

    def stop(self) -> None:
        """Cancel every goal this client has in flight and publish a zero Twist on cmd_vel."""
        if self.ros is None:
            return
        if not self.ros.is_connected:
            deadline = time.monotonic() + self.s.stop_reconnect_timeout_s
            while not self.ros.is_connected and time.monotonic() < deadline:
                time.sleep(0.05)
        if not self.ros.is_connected:
            log.error("stop: rosbridge at %s is unreachable; the cancel and zero twist could not be "
                      "sent. Stop the robot with its runstop.", self.url)
            return
        for goal in self._active:
            goal.cancel()
        self._active = []
        zero = {"x": 0.0, "y": 0.0, "z": 0.0}
        self.cmd_vel.publish(roslibpy.Message({"linear": zero, "angular": dict(zero)}))
        log.info("stop: cancelled goals and sent a zero twist on %s", self.s.cmd_vel_topic)
