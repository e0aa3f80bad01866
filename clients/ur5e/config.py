"""The ``ur5e:`` section of a config file: every client setting, validated (unknown keys are errors).

Defaults are Viam's own names: the app names new resources ``<type>-1`` (``arm-1``,
``camera-1``, ``gripper-1``, ``vision-1``), the motion service is ``builtin`` and the
frame system's root is ``world``. Credentials come from the environment variables
``VIAM_API_KEY`` / ``VIAM_API_KEY_ID`` (names configurable), never from argv.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, get_type_hints

from genmos.client.geometry import quat_to_matrix
from genmos.client.types import Pose


class UR5eConfigError(ValueError):
    """The ``ur5e:`` section is malformed; the message names the key."""


@dataclass(frozen=True)
class PoseConfig:
    """A pose in a config: ``position`` (x, y, z) m and ``orientation`` quaternion (x, y, z, w)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def pose(self) -> Pose:
        return Pose(tuple(self.position), tuple(self.orientation))


@dataclass(frozen=True)
class ConnectionConfig:
    credentials: str = "api_key"          # api_key (from the environment) | none
    api_key_env: str = "VIAM_API_KEY"     # environment variable holding the API key
    api_key_id_env: str = "VIAM_API_KEY_ID"   # environment variable holding the API key id (a UUID)
    insecure: bool = False                # plain-text gRPC (only for a local machine without TLS)
    disable_webrtc: bool = False          # dial gRPC directly instead of WebRTC (local machines)
    dial_timeout_s: float = 20.0          # SDK DialOptions.timeout
    initial_connection_attempts: int = 3  # SDK default
    call_timeout_s: float = 30.0          # every SDK call but moves
    move_timeout_s: float = 120.0         # a move_to_position / motion move


@dataclass(frozen=True)
class MotionConfig:
    use_motion_service: bool = False      # plan moves with the motion service instead of Arm.move_to_position
    service: str = "builtin"              # motion service name
    component: str | None = None          # frame the motion service moves (default: the arm)
    reference_frame: str = "world"        # frame of the destinations and poses (= GenMOS world frame)


@dataclass(frozen=True)
class FramesConfig:
    # the arm's base frame in the GenMOS world frame (identity: world = base frame)
    base_in_world: PoseConfig = field(default_factory=PoseConfig)
    # the camera's frame (Viam camera frame: +z out of the lens, +x right, +y down) in the
    # end-effector frame (arm mode) or in the motion component's frame (motion mode)
    camera_in_ee: PoseConfig = field(default_factory=PoseConfig)


@dataclass(frozen=True)
class CloudConfig:
    units: str = "m"                      # m (what the RDK writes) | mm
    frame: str = "camera"                 # camera (the camera's own frame) | world
    crop_min: tuple[float, float, float] | None = None   # world box; default: the agent's search region
    crop_max: tuple[float, float, float] | None = None
    every_step: bool = True               # send a fresh cloud with every observation


@dataclass(frozen=True)
class DetectorConfig:
    labels: dict[str, str] = field(default_factory=dict)   # vision class_name -> object id ({}: same names)
    min_confidence: float = 0.5


@dataclass(frozen=True)
class SnapConfig:
    enabled: bool = False                 # thesis work-around: move to the nearest known-reachable viewpoint
    viewpoints: tuple[PoseConfig, ...] = ()   # camera poses (world frame, GenMOS camera: +x forward)


@dataclass(frozen=True)
class LevelConfig:
    enabled: bool = False                 # thesis work-around: roll the wrist so the image is level
    joint_index: int = 5                  # the wrist joint turning the flange about the end-effector z
    joint_sign: float = 1.0               # +1 if a positive joint angle turns the flange about +z


@dataclass(frozen=True)
class UR5eConfig:
    robot_id: str | None = None
    arm: str = "arm-1"
    camera: str = "camera-1"
    gripper: str | None = "gripper-1"     # null: Find is not signalled
    vision: str = "vision-1"              # vision service (detector) run on ``camera``
    image_sources: tuple[str, ...] = ()   # get_images filter_source_names (empty: all)
    connection: ConnectionConfig = field(default_factory=ConnectionConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    snap: SnapConfig = field(default_factory=SnapConfig)
    level: LevelConfig = field(default_factory=LevelConfig)

    def __post_init__(self):
        c = self.connection
        if c.credentials not in ("api_key", "none"):
            raise UR5eConfigError(f"ur5e.connection.credentials must be api_key or none, got {c.credentials!r}")
        if c.credentials == "api_key" and c.insecure and c.disable_webrtc:
            raise UR5eConfigError(
                "ur5e.connection: viam-sdk cannot send an API key over an insecure direct connection "
                "(insecure: true with disable_webrtc: true); use TLS (insecure: false), WebRTC, or credentials: none")
        for name in ("dial_timeout_s", "call_timeout_s", "move_timeout_s"):
            v = getattr(c, name)
            if not (v > 0 and math.isfinite(v)):
                raise UR5eConfigError(f"ur5e.connection.{name} must be a positive number, got {v}")
        if self.cloud.units not in ("m", "mm"):
            raise UR5eConfigError(f"ur5e.cloud.units must be m or mm, got {self.cloud.units!r}")
        if self.cloud.frame not in ("camera", "world"):
            raise UR5eConfigError(f"ur5e.cloud.frame must be camera or world, got {self.cloud.frame!r}")
        if (self.cloud.crop_min is None) != (self.cloud.crop_max is None):
            raise UR5eConfigError("ur5e.cloud: give both crop_min and crop_max, or neither")
        if not 0.0 <= self.detector.min_confidence <= 1.0:
            raise UR5eConfigError(f"ur5e.detector.min_confidence must be in [0, 1], got {self.detector.min_confidence}")
        if self.snap.enabled and not self.snap.viewpoints:
            raise UR5eConfigError("ur5e.snap.enabled needs at least one entry in ur5e.snap.viewpoints")
        if self.level.joint_sign not in (1.0, -1.0):
            raise UR5eConfigError(f"ur5e.level.joint_sign must be 1 or -1, got {self.level.joint_sign}")
        for where, p in [("frames.base_in_world", self.frames.base_in_world),
                         ("frames.camera_in_ee", self.frames.camera_in_ee),
                         *((f"snap.viewpoints[{i}]", v) for i, v in enumerate(self.snap.viewpoints))]:
            try:
                quat_to_matrix(p.orientation)
            except ValueError as e:
                raise UR5eConfigError(f"ur5e.{where}.orientation: {e}") from None


def parse_config(section: dict | None) -> UR5eConfig:
    """Build a UR5eConfig from the ``ur5e:`` mapping; raises UR5eConfigError naming the bad key."""
    return _build(UR5eConfig, section or {}, "ur5e")


def _build(cls, data: Any, path: str):
    if not isinstance(data, dict):
        raise UR5eConfigError(f"{path} must be a mapping, got {type(data).__name__}")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise UR5eConfigError(f"unknown key(s) in {path}: {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    kwargs = {k: _value(hints[k], v, f"{path}.{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise UR5eConfigError(f"{path}: {e}") from None


def _value(tp, v, path):
    import types
    import typing

    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        tp = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if is_dataclass(tp):
        return _build(tp, v, path)
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise UR5eConfigError(f"{path} must be a list, got {v!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], x, f"{path}[{i}]") for i, x in enumerate(v))
        if len(v) != len(args):
            raise UR5eConfigError(f"{path} must have {len(args)} entries, got {len(v)}")
        return tuple(_value(a, x, f"{path}[{i}]") for i, (a, x) in enumerate(zip(args, v)))
    if origin is dict:
        if not isinstance(v, dict):
            raise UR5eConfigError(f"{path} must be a mapping, got {v!r}")
        return {str(k): str(x) for k, x in v.items()}
    if tp is bool:
        if not isinstance(v, bool):
            raise UR5eConfigError(f"{path} must be true or false, got {v!r}")
        return v
    if tp in (int, float):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (tp is int and not isinstance(v, int)):
            raise UR5eConfigError(f"{path} must be a{'n integer' if tp is int else ' number'}, got {v!r}")
        if not math.isfinite(v):
            raise UR5eConfigError(f"{path} must be finite, got {v!r}")
        return tp(v)
    if tp is str:
        if not isinstance(v, str) or not v:
            raise UR5eConfigError(f"{path} must be a non-empty string, got {v!r}")
        return v
    return v
