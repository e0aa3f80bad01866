"""The ``movo:`` section of the client's config file: every topic, frame, action and limit.

Defaults are the names of Kinova's MOVO stack (``movo_common`` / ``movo_robot``,
ROS 1): the Kinect V2 (``kinect2_bridge``, base name ``kinect2``) publishes
``/kinect2/sd/points`` in ``kinect2_ir_optical_frame``; ``robot_state_publisher``
puts ``kinect2_rgb_optical_frame`` on ``/tf``; ``movo_move_base`` is MOVO's
MoveBase action server (it forwards to ``move_base``, remapped to
``move_base_navi``); the torso and head are the ``FollowJointTrajectory``
actions ``/movo/torso_controller/...`` (joint ``linear_joint``) and
``/movo/head_controller/...`` (``pan_joint``, ``tilt_joint``);
``/movo/manual_override/cmd_vel`` is the highest-priority input of MOVO's
``cmd_vel`` mux; ``/movo/voice/text`` is spoken by ``movo_voice``. The kinematic
offsets are MOVO's URDF (``movo_description``). Unknown keys are an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any


class SettingsError(ValueError):
    """The ``movo:`` section has an unknown key or a bad value."""


@dataclass(frozen=True)
class Kinematics:
    """MOVO's camera chain: base (x, y, yaw) -> torso (z) -> pan -> tilt -> camera.

    ``pan_axis``: the pan joint's axis in ``base_frame`` at ``linear_joint`` = 0 (m; the torso
    lifts it 1:1). ``tilt_offset``: pan axis -> tilt axis in the head frame (x forward, y left,
    z up, turned by the head yaw). ``camera_offset``: tilt axis -> camera in the GenMOS camera
    frame (x forward, y left, z up). Head yaw (world) = base yaw + ``pan_sign`` * pan joint;
    camera pitch (positive looks down) = ``tilt_sign`` * tilt joint. Limits in m / rad.
    """

    pan_axis: tuple[float, float, float] = (0.2744902, 0.0, 0.8703151)
    tilt_offset: tuple[float, float, float] = (0.0, -0.026, 0.09075)
    camera_offset: tuple[float, float, float] = (0.0350877, -0.069, 0.10026)
    pan_sign: float = -1.0
    tilt_sign: float = -1.0
    torso_limits: tuple[float, float] = (0.0, 0.472)
    pan_limits: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    tilt_limits: tuple[float, float] = (-math.pi / 2, math.pi / 2)


@dataclass(frozen=True)
class MovoSettings:
    """Every client setting (see configs/movo.yaml for the meaning of each)."""

    robot_id: str = "movo"
    transport: str = "asyncio"
    connect_timeout_s: float = 10.0
    # frames
    world_frame: str = "map"
    base_frame: str = "base_link"
    camera_frame: str = "kinect2_rgb_optical_frame"
    camera_frame_is_optical: bool = True
    camera_pose_topic: str | None = None
    tf_topic: str = "/tf"
    tf_static_topic: str = "/tf_static"
    tf_timeout_s: float = 3.0
    # perception
    cloud_topic: str = "/kinect2/sd/points"
    cloud_throttle_ms: int = 500
    cloud_timeout_s: float = 5.0
    observe_cloud: bool = False
    detections_topic: str = "/genmos/detections"
    detection_timeout_s: float = 2.0
    detection_labels: dict[str, str] = field(default_factory=dict)
    min_score: float = 0.0
    image_topics: dict[str, str] = field(default_factory=dict)
    image_throttle_ms: int = 1000
    # motion
    move_base_action: str = "/movo_move_base"
    torso_action: str = "/movo/torso_controller/follow_joint_trajectory"
    torso_joint: str = "linear_joint"
    head_action: str = "/movo/head_controller/follow_joint_trajectory"
    pan_joint: str = "pan_joint"
    tilt_joint: str = "tilt_joint"
    joint_states_topic: str | None = "/joint_states"
    torso_speed: float = 0.05
    head_speed: float = 0.5
    base_timeout_s: float = 120.0
    joint_timeout_s: float = 30.0
    turn_base_beyond_rad: float = 0.5
    base_skip_m: float = 0.03
    base_skip_rad: float = 0.03
    base_reach_min: tuple[float, float] | None = None
    base_reach_max: tuple[float, float] | None = None
    cmd_vel_topic: str = "/movo/manual_override/cmd_vel"
    stop_reconnect_timeout_s: float = 5.0
    kinematics: Kinematics = field(default_factory=Kinematics)
    # find
    find_signal: str = "speech"
    speech_topic: str = "/movo/voice/text"
    speech_text: str = "I found the {ids}"
    nod_rad: float = 0.3
    confirm_find: str = "detection"

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> MovoSettings:
        """Build from the config's ``movo:`` mapping; raises SettingsError naming the bad key."""
        data = dict(data or {})
        kin = data.pop("kinematics", None) or {}
        if not isinstance(kin, dict):
            raise SettingsError("movo.kinematics must be a mapping")
        kwargs = _convert(cls, data, "movo")
        kwargs["kinematics"] = Kinematics(**_convert(Kinematics, kin, "movo.kinematics"))
        s = cls(**kwargs)
        s._validate()
        return s

    def _validate(self) -> None:
        choice = {"transport": ("asyncio", "twisted"), "find_signal": ("speech", "nod", "none"),
                  "confirm_find": ("detection", "declared")}
        for key, allowed in choice.items():
            if getattr(self, key) not in allowed:
                raise SettingsError(f"movo.{key} must be one of {list(allowed)}, got {getattr(self, key)!r}")
        for key in ("connect_timeout_s", "tf_timeout_s", "cloud_timeout_s", "detection_timeout_s",
                    "torso_speed", "head_speed", "base_timeout_s", "joint_timeout_s"):
            if not getattr(self, key) > 0:
                raise SettingsError(f"movo.{key} must be > 0, got {getattr(self, key)}")
        if (self.base_reach_min is None) != (self.base_reach_max is None):
            raise SettingsError("movo: give both base_reach_min and base_reach_max, or neither")
        if self.base_reach_min is not None and any(
                a > b for a, b in zip(self.base_reach_min, self.base_reach_max)):
            raise SettingsError("movo.base_reach_min must not exceed base_reach_max")
        k = self.kinematics
        for key in ("torso_limits", "pan_limits", "tilt_limits"):
            lo, hi = getattr(k, key)
            if lo > hi:
                raise SettingsError(f"movo.kinematics.{key}: lower {lo} exceeds upper {hi}")
        for key in ("pan_sign", "tilt_sign"):
            if getattr(k, key) not in (1.0, -1.0):
                raise SettingsError(f"movo.kinematics.{key} must be 1 or -1, got {getattr(k, key)}")


def _convert(cls, data: dict, path: str) -> dict:
    """Check keys against ``cls``'s fields and coerce tuples / numbers / labels."""
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known) - {"kinematics"})
    if unknown:
        raise SettingsError(f"unknown key(s) in {path}: {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    out = {}
    for key, value in data.items():
        default = getattr(cls(), key) if cls is Kinematics else known[key].default
        try:
            out[key] = _coerce(key, value, default)
        except (TypeError, ValueError) as e:
            raise SettingsError(f"{path}.{key}: {e}") from None
    return out


def _coerce(key: str, value, default):
    if key in ("detection_labels", "image_topics"):
        if not isinstance(value, dict):
            raise TypeError("must be a mapping" + (" of detector class id -> object id" if key == "detection_labels"
                                                   else " of image name -> sensor_msgs/Image topic"))
        return {str(k): str(v) for k, v in value.items()}
    if value is None:
        return None
    if isinstance(default, tuple) or key in ("base_reach_min", "base_reach_max"):
        n = len(default) if isinstance(default, tuple) else 2
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise TypeError(f"must be a list of {n} numbers, got {value!r}")
        out = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in out):
            raise ValueError(f"must be finite, got {value!r}")
        return out
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise TypeError(f"must be true or false, got {value!r}")
        return value
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"must be a number, got {value!r}")
        return type(default)(value)
    if isinstance(default, str) or default is None:
        if not isinstance(value, str):
            raise TypeError(f"must be a string, got {value!r}")
        return value
    return value
