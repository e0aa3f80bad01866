"""Camera goal -> a synchronized body + arm command, and waiting on its feedback.

The GenMOS goal is a camera pose (x forward). The hand pose that puts the
hand camera there is ``world_tform_sensor_goal @ inv(hand_tform_sensor)``
(the sensor is optical, hence ``camera_to_optical``). The body stands
``stand_distance_m`` behind the hand goal along the camera's horizontal
heading, facing it; the goal is unreachable when the hand is farther than
``arm_reach_m`` from the shoulder at that stand pose, or the stand pose is
more than ``max_walk_m`` away.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from bosdyn.api import arm_command_pb2, basic_command_pb2
from bosdyn.api.spot import robot_command_pb2 as spot_command_pb2
from bosdyn.client.robot_command import RobotCommandBuilder
from bosdyn.geometry import EulerZXY

from genmos.client.geometry import camera_to_optical, matrix_to_quat, quat_xyzw_to_wxyz
from genmos.client.types import Pose

from .frames import pose_to_matrix
from .settings import MotionSettings

log = logging.getLogger("genmos_clients.spot.motion")


@dataclass(frozen=True)
class MovePlan:
    """Where the body stands (x, y, heading in the world frame) and the world hand pose (4x4)."""

    body_x: float
    body_y: float
    heading: float
    world_tform_hand: np.ndarray
    shoulder_distance: float
    walk_distance: float
    turn: float  # heading change of the body, radians


class Unreachable(Exception):
    """The camera goal cannot be reached from any stand pose this client plans."""


def plan_move(goal: Pose, hand_tform_sensor: np.ndarray, world_tform_body: np.ndarray,
              m: MotionSettings) -> MovePlan:
    """Stand pose + hand pose for the camera ``goal``; raises Unreachable with the reason."""
    world_tform_sensor = pose_to_matrix(camera_to_optical(goal))
    world_tform_hand = world_tform_sensor @ np.linalg.inv(hand_tform_sensor)
    hand = world_tform_hand[:3, 3]
    fwd = pose_to_matrix(goal)[:3, 0]
    body = world_tform_body[:3, 3]
    if np.hypot(fwd[0], fwd[1]) > 0.2:  # the camera looks sideways enough to face its heading
        heading = float(np.arctan2(fwd[1], fwd[0]))
    else:  # looking (nearly) straight down or up: face the goal from where the body is
        d = hand[:2] - body[:2]
        heading = float(np.arctan2(d[1], d[0])) if np.hypot(*d) > 1e-6 else _yaw(world_tform_body)
    stand = hand[:2] - m.stand_distance_m * np.array([np.cos(heading), np.sin(heading)])
    c, s = np.cos(heading), np.sin(heading)
    ox, oy, oz = m.shoulder_offset_m
    shoulder = np.array([stand[0] + c * ox - s * oy, stand[1] + s * ox + c * oy, body[2] + oz])
    reach = float(np.linalg.norm(hand - shoulder))
    walk = float(np.hypot(*(stand - body[:2])))
    if reach > m.arm_reach_m:
        raise Unreachable(f"the hand goal {np.round(hand, 2).tolist()} is {reach:.2f} m from the shoulder "
                          f"(arm_reach_m {m.arm_reach_m})")
    if walk > m.max_walk_m:
        raise Unreachable(f"the stand pose is {walk:.2f} m away (max_walk_m {m.max_walk_m})")
    turn = float(np.angle(np.exp(1j * (heading - _yaw(world_tform_body)))))
    return MovePlan(float(stand[0]), float(stand[1]), heading, world_tform_hand, reach, walk, turn)


def build_move_command(plan: MovePlan, world_frame: str, m: MotionSettings):
    """One RobotCommand: walk to the stand pose (SE2 trajectory) and move the hand (Cartesian)."""
    params = _mobility_params(m)
    mobility = RobotCommandBuilder.synchro_se2_trajectory_point_command(
        plan.body_x, plan.body_y, plan.heading, frame_name=world_frame, params=params)
    p = plan.world_tform_hand[:3, 3]
    qw, qx, qy, qz = quat_xyzw_to_wxyz(matrix_to_quat(plan.world_tform_hand[:3, :3]))
    arm = RobotCommandBuilder.arm_pose_command(float(p[0]), float(p[1]), float(p[2]), qw, qx, qy, qz,
                                               world_frame, seconds=arm_seconds(plan, m))
    return RobotCommandBuilder.build_synchro_command(mobility, arm)


def arm_seconds(plan: MovePlan, m: MotionSettings) -> float:
    """Hand trajectory duration: ``arm_move_s``, or as long as the walk takes at the speed limits
    (the hand goal is in the world frame, so the arm arrives with the body, not ahead of it)."""
    return max(m.arm_move_s, plan.walk_distance / m.max_linear_speed + abs(plan.turn) / m.max_angular_speed)


def _mobility_params(m: MotionSettings):
    params = RobotCommandBuilder.mobility_params(body_height=m.body_height_m, footprint_R_body=EulerZXY(),
                                                 locomotion_hint=spot_command_pb2.HINT_AUTO)
    lim = params.vel_limit
    lim.max_vel.linear.x = lim.max_vel.linear.y = m.max_linear_speed
    lim.max_vel.angular = m.max_angular_speed
    lim.min_vel.linear.x = lim.min_vel.linear.y = -m.max_linear_speed
    lim.min_vel.angular = -m.max_angular_speed
    return params


_SE2 = basic_command_pb2.SE2TrajectoryCommand.Feedback
_ARM = arm_command_pb2.ArmCartesianCommand.Feedback
_CMD = basic_command_pb2.RobotCommandFeedbackStatus


def wait_for_move(command_client, cmd_id: int, m: MotionSettings, rpc_timeout: float) -> tuple[bool, str]:
    """Poll ``robot_command_feedback`` until body and arm arrived (True) or failed / timed out (False).

    Body done: SE2 trajectory STATUS_AT_GOAL, or STATUS_NEAR_GOAL with the body settled. Arm done: Cartesian
    STATUS_TRAJECTORY_COMPLETE; STALLED or CANCELLED fail. A command no longer processing
    (overridden, timed out, robot frozen) fails. Returns (ok, why).
    """
    deadline = time.monotonic() + m.move_timeout_s
    while True:
        fb = command_client.robot_command_feedback(cmd_id, timeout=rpc_timeout).feedback.synchronized_feedback
        mob, arm = fb.mobility_command_feedback, fb.arm_command_feedback
        for name, part in (("body", mob), ("arm", arm)):
            if part.status not in (_CMD.STATUS_UNKNOWN, _CMD.STATUS_PROCESSING):
                return False, f"the {name} command ended: {_CMD.Status.Name(part.status)}"
        arm_status = arm.arm_cartesian_feedback.status
        if arm_status in (_ARM.STATUS_TRAJECTORY_STALLED, _ARM.STATUS_TRAJECTORY_CANCELLED):
            return False, f"the arm did not reach the goal: {_ARM.Status.Name(arm_status)}"
        se2 = mob.se2_trajectory_feedback
        body_done = se2.status == _SE2.STATUS_AT_GOAL or (
            se2.status == _SE2.STATUS_NEAR_GOAL and se2.body_movement_status == _SE2.BODY_STATUS_SETTLED)
        if body_done and arm_status == _ARM.STATUS_TRAJECTORY_COMPLETE:
            return True, "arrived"
        if time.monotonic() >= deadline:
            return False, (f"timed out after {m.move_timeout_s} s (body {_SE2.Status.Name(mob.se2_trajectory_feedback.status)}"
                           f", arm {_ARM.Status.Name(arm_status)})")
        time.sleep(m.feedback_interval_s)


def _yaw(m: np.ndarray) -> float:
    return float(np.arctan2(m[1, 0], m[0, 0]))
