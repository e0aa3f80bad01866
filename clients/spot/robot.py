"""``SpotRobot``: the GenMOS Robot protocol on a connected Spot with an arm.

- camera pose: the hand camera's optical sensor frame in the world frame, from
  the image response's own transform snapshot, turned x-forward;
- region cloud: hand + body depth images back-projected, in the world frame,
  cropped to the search region (float32);
- observe: the detector's 2D boxes lifted to 3D boxes with the hand depth
  image, plus (``cloud.on_observe``) the hand depth cloud for occupancy;
- move_to: walk to a stand pose and move the hand in one synchronized command,
  wait on feedback; False if unreachable, refused or failed (the server replans);
- signal_find: open and close the gripper; confirms the declared ids the last
  observation (from the same view) detected;
- stop: ``RobotCommandBuilder.stop_command()``, retried for ``stop_retry_s``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from bosdyn.api import gripper_command_pb2, image_pb2
from bosdyn.client.exceptions import Error as BosdynError
from bosdyn.client.exceptions import ResponseError, RpcError
from bosdyn.client.frame_helpers import get_vision_tform_body
from bosdyn.client.image import UnknownImageSourceError, build_image_request
from bosdyn.client.network_compute_bridge_client import ExternalServerError
from bosdyn.client.robot_command import RobotCommandBuilder

from genmos.client.types import Detection, Find, MoveViewpoint, Observation, Pose

from .cloud import crop_to_box, decode_depth, depth_cloud_in_world
from .connection import SpotConnection, send_stop
from .detector import Detector, lift_detection
from .frames import (
    FrameError,
    camera_pose_from_image,
    se3_to_matrix,
    snapshot_tform,
    world_tform_sensor,
)
from .motion import Unreachable, build_move_command, plan_move, wait_for_move
from .settings import SpotSettings

log = logging.getLogger("genmos_clients.spot.robot")

_CLAW = gripper_command_pb2.ClawGripperCommand.Feedback


@dataclass
class RegionBox:
    """The search region (world frame): ``center`` None until the first region cloud, then fixed."""

    size: tuple[float, float, float]
    center: tuple[float, float, float] | None = None

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        c, h = np.asarray(self.center, dtype=float), np.asarray(self.size, dtype=float) / 2
        return c - h, c + h


class SpotRobot:
    """Robot protocol over a SpotConnection. ``object_ids``: the agent's targets (other labels are dropped)."""

    def __init__(self, conn: SpotConnection, settings: SpotSettings, region: RegionBox,
                 object_ids, detector: Detector):
        self.conn = conn
        self.s = settings
        self.region = region
        self.object_ids = set(object_ids)
        self.detector = detector
        self.timeout = settings.rpc_timeout_s
        self._pose: Pose | None = None  # camera pose of the last hand capture since the last motion
        self._last_detected: set[str] = set()
        self._last_images: dict[str, np.ndarray] = {}
        self._hand_sensor: np.ndarray | None = None

    # --- images --------------------------------------------------------------------------
    def _depth_request(self, source: str):
        return build_image_request(source, image_format=image_pb2.Image.FORMAT_RAW,
                                   pixel_format=image_pb2.Image.PIXEL_FORMAT_DEPTH_U16)

    def _color_request(self):
        fmt = image_pb2.Image.FORMAT_RAW if self.s.hand.color_format == "raw" else image_pb2.Image.FORMAT_JPEG
        return build_image_request(self.s.hand.color_source, image_format=fmt,
                                   pixel_format=image_pb2.Image.PIXEL_FORMAT_RGB_U8)

    def _get_images(self, requests) -> list:
        try:
            return list(self.conn.image.get_image(requests, timeout=self.timeout))
        except UnknownImageSourceError:
            asked = [r.image_source_name for r in requests]
            known = sorted(src.name for src in self.conn.image.list_image_sources(timeout=self.timeout))
            missing = [a for a in asked if a not in known] or asked
            raise ValueError(f"Spot has no image source {missing}; its sources are {known} "
                             "(check spot.hand and spot.cloud.body_depth_sources)") from None

    def _note_hand_depth(self, depth) -> None:
        self._pose = camera_pose_from_image(depth, self.s.world_frame)
        self._last_images["hand_depth"] = np.nan_to_num(decode_depth(depth), nan=0.0)  # 0 = no return

    # --- Robot protocol --------------------------------------------------------------------
    def camera_pose(self) -> Pose:
        if self._pose is None:
            (depth,) = self._get_images([self._depth_request(self.s.hand.depth_source)])
            self._note_hand_depth(depth)
        return self._pose

    def region_cloud(self) -> np.ndarray:
        c = self.s.cloud
        sources = [self.s.hand.depth_source] if c.use_hand else []
        sources += [src for src in c.body_depth_sources if src not in sources]
        images = self._get_images([self._depth_request(src) for src in sources])
        for img in images:
            if img.source.name == self.s.hand.depth_source:
                self._note_hand_depth(img)
        if self.region.center is None:  # the server centers the region on this first camera pose
            self.region.center = tuple(self.camera_pose().position)
        pts = [depth_cloud_in_world(img, self.s.world_frame, c.min_depth_m, c.max_depth_m, c.stride)
               for img in images]
        cloud = crop_to_box(np.concatenate(pts) if pts else np.zeros((0, 3)), *self.region.bounds())
        log.debug("region cloud: %d points inside the region from %d depth images", len(cloud), len(images))
        return cloud

    def observe(self) -> Observation:
        color, depth = self._get_images([self._color_request(), self._depth_request(self.s.hand.depth_source)])
        self._note_hand_depth(depth)
        rgb = _decode_color(color)
        if rgb is not None:
            self._last_images["hand_color"] = rgb
        dets = self._detect(color, depth)
        self._last_detected = {d.label for d in dets}
        cloud = None
        if self.s.cloud.on_observe and self.region.center is not None:
            c = self.s.cloud
            pts = depth_cloud_in_world(depth, self.s.world_frame, c.min_depth_m, c.max_depth_m, c.stride)
            cloud = crop_to_box(pts, *self.region.bounds())
        return Observation(tuple(dets), cloud)

    def _detect(self, color, depth) -> list[Detection]:
        try:
            found = self.detector.detect(color, depth)
        except ExternalServerError as e:  # often a passing network glitch on the robot: retry once
            log.warning("network compute bridge error (%s); retrying once", e)
            found = self.detector.detect(color, depth)
        out: list[Detection] = []
        for d in found:
            oid = self.s.detector.labels.get(d.label, d.label)
            if oid not in self.object_ids:
                log.debug("detection label %r is no target; ignored", d.label)
                continue
            try:
                out.append(lift_detection(d, oid, depth, self.s.world_frame, self.s.detector))
            except FrameError as e:
                log.warning("dropped the detection of %r: it is in frame %r, which cannot be placed in the "
                            "%r frame: %s", oid, d.frame_name, self.s.world_frame, e)
        return out

    def move_to(self, action: MoveViewpoint) -> bool:
        self._pose, self._last_detected = None, set()
        try:
            plan = plan_move(action.goal, self._hand_tform_sensor(), self._world_tform_body(), self.s.motion)
        except Unreachable as e:
            log.warning("move to node %d declined: %s", action.node_id, e)
            return False
        cmd = build_move_command(plan, self.s.world_frame, self.s.motion)
        try:
            cmd_id = self.conn.command.robot_command(
                cmd, end_time_secs=time.time() + self.s.motion.move_timeout_s, timeout=self.timeout)
        except ResponseError as e:  # the robot refused the command (fault, not powered, unknown frame, ...)
            log.warning("Spot refused the move to node %d: %s: %s", action.node_id, type(e).__name__, e)
            return False
        ok, why = wait_for_move(self.conn.command, cmd_id, self.s.motion, self.timeout)
        if not ok:
            log.warning("move to node %d failed: %s", action.node_id, why)
        log.debug("move to node %d: walked %.2f m, hand %.2f m from the shoulder: %s",
                  action.node_id, plan.walk_distance, plan.shoulder_distance, why)
        return ok

    def signal_find(self, action: Find) -> list[str]:
        confirmed = sorted(set(action.object_ids) & self._last_detected)
        if self.s.find_gripper:
            for cmd in (RobotCommandBuilder.claw_gripper_open_command(),
                        RobotCommandBuilder.claw_gripper_close_command()):
                self._gripper(cmd)
        return confirmed

    def _gripper(self, cmd) -> None:
        cmd_id = self.conn.command.robot_command(cmd, timeout=self.timeout)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            fb = self.conn.command.robot_command_feedback(cmd_id, timeout=self.timeout)
            status = fb.feedback.synchronized_feedback.gripper_command_feedback.claw_gripper_feedback.status
            if status in (_CLAW.STATUS_AT_GOAL, _CLAW.STATUS_APPLYING_FORCE):
                return
            time.sleep(self.s.motion.feedback_interval_s)
        log.warning("the gripper did not report reaching its goal within 3 s")

    def stop(self) -> None:
        """Send the stop command; retry for ``stop_retry_s`` if the robot cannot be reached."""
        self._pose = None
        deadline = time.monotonic() + self.s.stop_retry_s
        attempt = 0
        while True:
            attempt += 1
            try:
                send_stop(self.conn.command, timeout=min(self.timeout, 2.0))
                log.info("Spot stopped (stop command accepted%s)", f" on attempt {attempt}" if attempt > 1 else "")
                return
            except RpcError as e:
                if time.monotonic() >= deadline:
                    raise RuntimeError(f"could not send the stop command to Spot ({attempt} attempts in "
                                       f"{self.s.stop_retry_s} s): {type(e).__name__}: {e}") from None
                if attempt == 1:
                    log.warning("cannot reach Spot to stop it (%s); retrying for %.0f s",
                                type(e).__name__, self.s.stop_retry_s)
                time.sleep(0.2)
            except BosdynError as e:
                raise RuntimeError(f"Spot refused the stop command: {type(e).__name__}: {e}") from None

    def camera_images(self) -> dict[str, np.ndarray]:
        """The last hand color (RGB uint8, when captured raw) and depth (float32 m, 0 = no return)."""
        return dict(self._last_images)

    # --- frames ----------------------------------------------------------------------------
    def _hand_tform_sensor(self) -> np.ndarray:
        """The hand camera's optical frame in the hand frame (hand_depth source's snapshot; the
        camera is rigid on the hand, so it is read once)."""
        if self._hand_sensor is None:
            self._hand_sensor = self._read_hand_tform_sensor()
        return self._hand_sensor

    def _read_hand_tform_sensor(self) -> np.ndarray:
        (depth,) = self._get_images([self._depth_request(self.s.hand.depth_source)])
        shot = depth.shot
        try:
            return snapshot_tform(shot.transforms_snapshot, self.s.hand_frame, shot.frame_name_image_sensor)
        except FrameError:  # snapshot without the hand frame: combine with the robot state's hand pose
            world_tform_hand = self._state_tform(self.s.world_frame, self.s.hand_frame)
            return np.linalg.inv(world_tform_hand) @ world_tform_sensor(depth, self.s.world_frame)

    def _world_tform_body(self) -> np.ndarray:
        if self.s.world_frame == "vision" and self.s.body_frame == "body":
            snap = self._state().kinematic_state.transforms_snapshot
            return se3_to_matrix(get_vision_tform_body(snap))
        return self._state_tform(self.s.world_frame, self.s.body_frame)

    def _state(self):
        return self.conn.state.get_robot_state(timeout=self.timeout)

    def _state_tform(self, a: str, b: str) -> np.ndarray:
        return snapshot_tform(self._state().kinematic_state.transforms_snapshot, a, b)


def _decode_color(image_response) -> np.ndarray | None:
    """RAW RGB / greyscale -> (rows, cols, 3) uint8; None for compressed images (not decoded here)."""
    img = image_response.shot.image
    if img.format != image_pb2.Image.FORMAT_RAW:
        return None
    data = np.frombuffer(img.data, dtype=np.uint8)
    if img.pixel_format == image_pb2.Image.PIXEL_FORMAT_RGB_U8 and data.size == img.rows * img.cols * 3:
        return data.reshape(img.rows, img.cols, 3).copy()
    if img.pixel_format == image_pb2.Image.PIXEL_FORMAT_GREYSCALE_U8 and data.size == img.rows * img.cols:
        return np.repeat(data.reshape(img.rows, img.cols, 1), 3, axis=2)
    return None
