"""``UR5eRobot``: the :class:`genmos.client.robot.Robot` protocol over a Viam machine.

World frame: the arm's base frame placed by ``frames.base_in_world`` (identity by default);
with the motion service, the service's ``reference_frame`` (``world``) is the GenMOS world.

- camera_pose: ``Arm.get_end_position`` (or ``Motion.get_pose`` of the motion component) in mm
  and orientation-vector degrees, composed with the camera mount ``frames.camera_in_ee``.
- region_cloud: ``Camera.get_point_cloud`` (PCD) -> metres -> world -> cropped -> float32.
- observe: ``Vision.get_detections_from_camera`` as label-only detections (+ a fresh cloud).
- move_to: ``Arm.move_to_position`` (or ``Motion.move``); a refused move (an error status from
  the machine, or ``move`` returning False) returns False so the server replans; a lost
  connection raises. Optional snapping and levelling (``snap``, ``level``).
- signal_find: gripper open then grab (thesis); confirms the declared ids the detector sees.
- stop: ``Arm.stop`` and ``Gripper.stop``; raises if either could not be sent.
- camera_images: ``Camera.get_images`` decoded (RGB uint8, depth float32 m).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from genmos_clients.ur5e.config import UR5eConfig
from genmos_clients.ur5e.connection import MachineUnreachable, SdkLoop, is_lost
from genmos_clients.ur5e.conversions import (
    compose,
    inverse,
    pose_from_viam,
    pose_to_viam,
    transform_points,
)
from genmos_clients.ur5e.detector import LabelMapper
from genmos_clients.ur5e.images import decode_image
from genmos_clients.ur5e.motion import camera_from_ee, ee_goal, level_angle, snap_to_viewpoint
from genmos_clients.ur5e.pcd import parse_pcd
from grpclib import GRPCError
from viam.components.arm import Arm
from viam.components.camera import Camera
from viam.components.gripper import Gripper
from viam.proto.common import PoseInFrame
from viam.services.motion import MotionClient
from viam.services.vision import VisionClient

from genmos.client.types import Find, MoveViewpoint, Observation, Pose

log = logging.getLogger("genmos_clients.ur5e")

PCD_MIME = "pointcloud/pcd"


class UR5eRobot:
    """A UR5e (or any Viam arm with a wrist camera) as a GenMOS robot; see the module docstring.

    ``crop``: (min, max) world box the region cloud is cropped to, or None. ``targets``: the
    agent's object ids (vision classes are mapped onto them).
    """

    def __init__(self, sdk: SdkLoop, machine, cfg: UR5eConfig, targets, crop=None):
        self.sdk, self.machine, self.cfg = sdk, machine, cfg
        self.arm = Arm.from_robot(machine, cfg.arm)
        self.camera = Camera.from_robot(machine, cfg.camera)
        self.gripper = Gripper.from_robot(machine, cfg.gripper) if cfg.gripper else None
        self.vision = VisionClient.from_robot(machine, cfg.vision)
        self.motion = (MotionClient.from_robot(machine, cfg.motion.service)
                       if cfg.motion.use_motion_service else None)
        self.mover_name = cfg.motion.component or cfg.arm
        self.world_tform_base = cfg.frames.base_in_world.pose()
        self.ee_tform_optical = cfg.frames.camera_in_ee.pose()
        self.viewpoints = [v.pose() for v in cfg.snap.viewpoints]
        self.labels = LabelMapper(cfg.detector.labels, targets, cfg.detector.min_confidence)
        self.crop = None if crop is None else (np.asarray(crop[0], float), np.asarray(crop[1], float))
        self._scale = 0.001 if cfg.cloud.units == "mm" else 1.0

    # --- the SDK bridge ----------------------------------------------------------------------
    def _call(self, coro, what: str, timeout: float | None = None):
        t = timeout or self.cfg.connection.call_timeout_s
        try:
            return self.sdk.run(coro, t + 5.0, what)
        except GRPCError as e:
            if is_lost(e):
                raise MachineUnreachable(f"{what}: lost the Viam machine ({e.status.name}: {e.message})") from None
            raise
        except MachineUnreachable:
            raise
        except Exception as e:
            if is_lost(e):
                raise MachineUnreachable(f"{what}: lost the Viam machine ({type(e).__name__}: {e})") from None
            raise

    def _timeout(self) -> float:
        return self.cfg.connection.call_timeout_s

    # --- poses -------------------------------------------------------------------------------
    def ee_pose(self) -> Pose:
        """World pose of the frame the camera is mounted on (arm end effector or motion component)."""
        if self.motion is not None:
            pif = self._call(self.motion.get_pose(self.mover_name, self.cfg.motion.reference_frame,
                                                  timeout=self._timeout()), "motion get_pose")
            return pose_from_viam(pif.pose)
        p = self._call(self.arm.get_end_position(timeout=self._timeout()), "arm get_end_position")
        return compose(self.world_tform_base, pose_from_viam(p))

    def camera_pose(self) -> Pose:
        return camera_from_ee(self.ee_pose(), self.ee_tform_optical)

    # --- perception --------------------------------------------------------------------------
    def region_cloud(self) -> np.ndarray:
        data, mime = self._call(self.camera.get_point_cloud(timeout=self._timeout()), "camera get_point_cloud")
        if mime and str(mime) != PCD_MIME:
            raise ValueError(f"camera {self.cfg.camera!r} sent a point cloud of MIME type {mime!r}, not {PCD_MIME}")
        pts = parse_pcd(data) * self._scale
        if self.cfg.cloud.frame == "camera":
            world_tform_optical = compose(self.ee_pose(), self.ee_tform_optical)
            pts = transform_points(world_tform_optical, pts)
        if self.crop is not None:
            inside = np.all((pts >= self.crop[0]) & (pts <= self.crop[1]), axis=1)
            pts = pts[inside]
        return np.ascontiguousarray(pts, dtype=np.float32)

    def detect(self):
        boxes = self._call(self.vision.get_detections_from_camera(self.cfg.camera, timeout=self._timeout()),
                           "vision get_detections_from_camera")
        return self.labels.detections(boxes)

    def observe(self) -> Observation:
        cloud = self.region_cloud() if self.cfg.cloud.every_step else None
        return Observation(detections=self.detect(), cloud=cloud)

    def camera_images(self) -> dict[str, np.ndarray]:
        images, _meta = self._call(self.camera.get_images(filter_source_names=list(self.cfg.image_sources) or None,
                                                          timeout=self._timeout()), "camera get_images")
        out = {}
        for im in images:
            arr = decode_image(im.data, im.mime_type)
            if arr is not None:
                out[im.name or self.cfg.camera] = arr
        return out

    # --- motion ------------------------------------------------------------------------------
    def move_to(self, action: MoveViewpoint) -> bool:
        goal = action.goal
        if self.cfg.snap.enabled:
            i, goal = snap_to_viewpoint(goal, self.viewpoints)
            log.info("snapping the planned viewpoint %s to known viewpoint %d at %s", tuple(round(v, 2) for v in
                     action.goal.position), i, tuple(round(v, 2) for v in goal.position))
        world_tform_ee = ee_goal(goal, self.ee_tform_optical)
        mt = self.cfg.connection.move_timeout_s
        try:
            if self.motion is not None:
                dest = PoseInFrame(reference_frame=self.cfg.motion.reference_frame, pose=pose_to_viam(world_tform_ee))
                ok = self._call(self.motion.move(self.mover_name, dest, timeout=mt), "motion move", mt)
                if not ok:
                    log.warning("the motion service could not move %s to the viewpoint", self.mover_name)
                    return False
            else:
                base_tform_ee = compose(inverse(self.world_tform_base), world_tform_ee)
                self._call(self.arm.move_to_position(pose_to_viam(base_tform_ee), timeout=mt), "arm move_to_position", mt)
        except GRPCError as e:  # the machine answered: it refused or failed this move
            log.warning("the machine refused the move to %s: %s: %s",
                        tuple(round(v, 3) for v in goal.position), e.status.name, e.message)
            return False
        if self.cfg.level.enabled:
            self.level()
        return True

    def level(self) -> float:
        """Roll the wrist so the camera image is level; returns the joint change in degrees (0 if none)."""
        d = level_angle(self.ee_pose(), self.ee_tform_optical)
        if d is None or abs(d) < math.radians(0.5):
            return 0.0
        jp = self._call(self.arm.get_joint_positions(timeout=self._timeout()), "arm get_joint_positions")
        values = list(jp.values)
        j = self.cfg.level.joint_index
        if not 0 <= j < len(values):
            raise ValueError(f"ur5e.level.joint_index {j} is not a joint of arm {self.cfg.arm!r} ({len(values)} joints)")
        delta = self.cfg.level.joint_sign * math.degrees(d)
        values[j] += delta
        jp.values[:] = values
        mt = self.cfg.connection.move_timeout_s
        try:
            self._call(self.arm.move_to_joint_positions(jp, timeout=mt), "arm move_to_joint_positions", mt)
        except GRPCError as e:
            log.warning("could not level the gripper: %s: %s", e.status.name, e.message)
            return 0.0
        return delta

    def signal_find(self, action: Find) -> list[str]:
        if self.gripper is not None:
            self._call(self.gripper.open(timeout=self._timeout()), "gripper open")
            self._call(self.gripper.grab(timeout=self._timeout()), "gripper grab")
        seen = {d.label for d in self.detect()}
        return [oid for oid in action.object_ids if oid in seen]

    def stop(self) -> None:
        errors = []
        parts = [("arm", self.arm)] + ([("gripper", self.gripper)] if self.gripper is not None else [])
        for name, part in parts:
            try:
                self._call(part.stop(timeout=self._timeout()), f"{name} stop")
            except Exception as e:  # noqa: BLE001 - try every part, then report
                errors.append(f"{name}: {e}")
        if errors:
            raise RuntimeError("stop could not reach the machine (" + "; ".join(errors) + ")")
