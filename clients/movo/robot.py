"""``MovoRobot``: the :class:`genmos.client.robot.Robot` protocol for a MOVO over rosbridge.

Subscriptions (one rosbridge websocket, :mod:`.connection`): ``/tf`` and ``/tf_static``
(tf2_msgs/TFMessage, composed here by :mod:`.tf`, no tf2_web_republisher needed),
optionally a geometry_msgs/PoseStamped camera pose topic, sensor_msgs/JointState, the
sensor_msgs/PointCloud2 cloud topic (throttled by rosbridge) and the
vision_msgs/Detection3DArray detections topic. Motion through :mod:`.motion` (MoveBase,
the torso and head trajectories, cmd_vel); speech on a std_msgs/String topic.

Failure contract: ``move_to`` returns False when a goal fails (see :mod:`.motion`). A lost
rosbridge connection makes every later call raise :class:`RosbridgeConnectionLost` (the
search loop then stops the robot and ends); ``stop()`` waits briefly for roslibpy's
reconnection so the cancel and the zero twist reach the robot. A missing TF chain raises
:class:`~genmos_clients.movo.tf.TransformError`, a silent cloud topic TimeoutError.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Self

import numpy as np
import roslibpy

from genmos.client.geometry import optical_to_camera, yaw_pitch_from_quat
from genmos.client.types import Find, MoveViewpoint, Observation, Pose

from . import kinematics
from .cloud import crop_to_box, decode_points
from .connection import Connection, Latest, RosbridgeConnectionLost, RosbridgeUnreachable
from .detections import to_world
from .images import ImageFormatError, decode_image
from .motion import Motion
from .settings import MovoSettings
from .tf import (
    TFBuffer,
    TransformError,
    matrix_to_pose,
    pose_msg_to_matrix,
    strip_frame,
    transform_points,
)

__all__ = ["MovoRobot", "RosbridgeConnectionLost", "RosbridgeUnreachable"]

log = logging.getLogger("genmos_clients.movo")


class MovoRobot:
    """A MOVO behind the rosbridge at ``url`` (``ws://HOST:9090``). ``region``: (center or
    None, size) of the search region, world m, to crop clouds to (None: no crop; a None
    center is the camera position at the first ``region_cloud``). Use as a context manager
    (or ``connect()`` / ``close()``)."""

    def __init__(self, settings: MovoSettings, url: str, region=None):
        self.s = settings
        self.url = url
        self.region = region
        self.conn = Connection(url, settings.transport)
        self.tf = TFBuffer()
        self.motion: Motion | None = None
        self.speech = None
        self._clouds, self._detections, self._poses, self._joint_msgs = Latest(), Latest(), Latest(), Latest()
        self._joints_seen = 0  # joint state messages older than the last move
        self._last_joints: tuple[float, float, float] | None = None
        self._crop = None
        self._images: dict[str, Latest] = {}

    # --- connection ------------------------------------------------------------------------
    def connect(self) -> Self:
        """Connect, subscribe, and find the action servers; raises a ConnectionError naming what is missing."""
        s, c = self.s, self.conn
        c.connect(s.connect_timeout_s)
        try:
            c.subscribe(s.tf_topic, "tf2_msgs/TFMessage", self.tf.ingest)
            c.subscribe(s.tf_static_topic, "tf2_msgs/TFMessage", self.tf.ingest)
            c.subscribe(s.cloud_topic, "sensor_msgs/PointCloud2", self._clouds.put,
                        throttle_rate=s.cloud_throttle_ms, queue_length=1)
            c.subscribe(s.detections_topic, "vision_msgs/Detection3DArray", self._detections.put)
            if s.camera_pose_topic:
                c.subscribe(s.camera_pose_topic, "geometry_msgs/PoseStamped", self._poses.put)
            if s.joint_states_topic:
                c.subscribe(s.joint_states_topic, "sensor_msgs/JointState", self._joint_msgs.put,
                            throttle_rate=200, queue_length=1)
            for name, topic in s.image_topics.items():
                self._images[name] = Latest()
                c.subscribe(topic, "sensor_msgs/Image", self._images[name].put,
                            throttle_rate=s.image_throttle_ms, queue_length=1)
            if s.find_signal == "speech":
                self.speech = c.publisher(s.speech_topic, "std_msgs/String")
            c.warn_missing_topics(ignore={s.tf_static_topic})
            self.motion = Motion(c, s)
        except BaseException:
            c.close()
            raise
        return self

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Self:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- frames ------------------------------------------------------------------------------
    def _lookup(self, target: str, source: str) -> np.ndarray:
        """``target_tform_source``, waiting up to tf_timeout_s for TF to connect them."""
        deadline = time.monotonic() + self.s.tf_timeout_s
        while True:
            self.conn.check(f"looking up TF {target} <- {source}")
            n = self.tf.updates
            try:
                return self.tf.lookup(target, source)
            except TransformError:
                if time.monotonic() >= deadline:
                    raise
            self.tf.wait_for_update(n, min(0.2, max(0.0, deadline - time.monotonic())))

    def camera_pose(self) -> Pose:
        s = self.s
        self.conn.check("camera_pose")
        if s.camera_pose_topic:
            msg = self._poses.msg or self._poses.wait_newer(0, s.tf_timeout_s, self.conn.alive)
            if msg is None:
                self.conn.check("camera_pose")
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
        msg = self._clouds.wait_newer(self._clouds.count, s.cloud_timeout_s, self.conn.alive)
        self.conn.check("waiting for a point cloud")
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
        msg = self._detections.wait_newer(self._detections.count, s.detection_timeout_s, self.conn.alive)
        self.conn.check("waiting for detections")
        if msg is None:
            log.info("no Detection3DArray on %s within %g s: nothing detected", s.detections_topic,
                     s.detection_timeout_s)
            return ()
        return to_world(msg, self.tf, s.world_frame, s.detection_labels, s.min_score)

    def camera_images(self) -> dict[str, np.ndarray]:
        """The latest image of each ``image_topics`` entry received so far (name -> RGB uint8
        HxWx3 or depth float32 HxW m); an undecodable image is left out with a warning."""
        out = {}
        for name, latest in self._images.items():
            if latest.msg is None:
                continue
            try:
                out[name] = decode_image(latest.msg)
            except (ImageFormatError, KeyError) as e:
                log.warning("image %r from %s: %s", name, self.s.image_topics[name], e)
        return out

    def observe(self) -> Observation:
        dets = self._fresh_detections()
        cloud = self._fresh_cloud() if self.s.observe_cloud else None
        return Observation(detections=dets, cloud=cloud)

    # --- motion -----------------------------------------------------------------------------
    def _joint_state(self) -> tuple[float, float, float] | None:
        """Current (torso, pan, tilt): from a ``joint_states_topic`` message newer than the last
        move that names all three, else the last commanded values (None before the first move)."""
        msg = self._joint_msgs.msg
        if msg is not None and self._joint_msgs.count > self._joints_seen:
            pos = dict(zip(msg.get("name") or [], msg.get("position") or []))
            names = (self.s.torso_joint, self.s.pan_joint, self.s.tilt_joint)
            if all(n in pos for n in names):
                return tuple(float(pos[n]) for n in names)
        return self._last_joints

    def move_to(self, action: MoveViewpoint) -> bool:
        s, k = self.s, self.s.kinematics
        self.conn.check("move_to")
        base_now = self._base_pose()
        q, expected = kinematics.solve(k, action.goal, base_now[2] if base_now else 0.0, s.turn_base_beyond_rad,
                                       s.base_reach_min, s.base_reach_max)
        log.info("move to node %d: base (%.2f, %.2f, yaw %.2f), torso %.3f m, pan %.2f, tilt %.2f rad; "
                 "camera at %s", action.node_id, q.base_x, q.base_y, q.base_yaw, q.torso, q.pan, q.tilt,
                 tuple(round(v, 3) for v in expected.position))
        start = self._joint_state()
        if start is None:  # unknown start: time the trajectories for the longest possible motion
            start = tuple(lo if v - lo > hi - v else hi for v, (lo, hi) in
                          zip((q.torso, q.pan, q.tilt), (k.torso_limits, k.pan_limits, k.tilt_limits)))
        base_stays = base_now is not None and math.hypot(q.base_x - base_now[0], q.base_y - base_now[1]) <= \
            s.base_skip_m and abs(kinematics.wrap(q.base_yaw - base_now[2])) <= s.base_skip_rad
        if not self.motion.execute(q, start, move_base=not base_stays):
            return False
        self._last_joints = (q.torso, q.pan, q.tilt)
        self._joints_seen = self._joint_msgs.count
        # the pose actually reached: TF after the motion (two fresh messages so every edge updated)
        self.tf.wait_for_update(self.tf.updates + 1, s.tf_timeout_s)
        reached = self.camera_pose()
        err = float(np.linalg.norm(np.subtract(reached.position, action.goal.position)))
        yaw_g, pitch_g = yaw_pitch_from_quat(action.goal.orientation)
        yaw_r, pitch_r = yaw_pitch_from_quat(reached.orientation)
        log.info("reached camera %s (%.3f m from the goal; yaw %.2f vs %.2f, pitch %.2f vs %.2f)",
                 tuple(round(v, 3) for v in reached.position), err, yaw_r, yaw_g, pitch_r, pitch_g)
        return True

    def signal_find(self, action: Find) -> list[str]:
        s = self.s
        self.conn.check("signal_find")
        ids = ", ".join(action.object_ids)
        if s.find_signal == "speech":
            self.speech.publish(roslibpy.Message({"data": s.speech_text.format(ids=ids)}))
        elif s.find_signal == "nod":
            _, pan, tilt = self._joint_state() or (0.0, 0.0, 0.0)
            for t in (tilt + s.nod_rad * s.kinematics.tilt_sign, tilt):  # look down, then back
                self.motion.head_to(pan, t, s.nod_rad / s.head_speed, "nod")
        log.info("signalled find of %s", ids)
        if s.confirm_find == "declared":
            return list(action.object_ids)
        seen = {d.label for d in self._fresh_detections()}
        return [oid for oid in action.object_ids if oid in seen]

    def stop(self) -> None:
        """Cancel every goal this client has in flight and publish a zero Twist on cmd_vel."""
        if self.motion is not None:
            self.motion.stop()
