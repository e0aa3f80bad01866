"""The ``spot:`` section of a GenMOS Spot config: every client setting, SDK names as defaults.

Parsed into frozen dataclasses; an unknown key, a wrong type or an out-of-range
value raises :class:`SettingsError` naming the key's path (``spot.motion.arm_reach_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, get_args, get_origin, get_type_hints

BODY_DEPTH_SOURCES = ("frontleft_depth", "frontright_depth", "left_depth", "right_depth", "back_depth")


class SettingsError(ValueError):
    """The ``spot:`` config section is malformed; the message names the key."""


@dataclass(frozen=True)
class HandSettings:
    """Gripper camera sources (Spot Arm): depth registered into the color camera by default."""

    color_source: str = "hand_color_image"
    depth_source: str = "hand_depth_in_hand_color_frame"
    color_format: str = "raw"  # raw (decodable here, for camera_images) | jpeg (less bandwidth)


@dataclass(frozen=True)
class CloudSettings:
    """Region cloud: which depth sources, depth range kept, pixel subsampling stride."""

    use_hand: bool = True
    body_depth_sources: tuple[str, ...] = BODY_DEPTH_SOURCES
    min_depth_m: float = 0.15
    max_depth_m: float = 4.0
    stride: int = 2  # keep every stride-th pixel in rows and columns
    on_observe: bool = True  # each observation also sends the hand depth cloud (occupancy updates)


@dataclass(frozen=True)
class DetectorSettings:
    """Object detection. ``type``: network_compute_bridge (a model served to the robot) | none."""

    type: str = "network_compute_bridge"
    service: str = ""  # the worker's name in the robot's directory (required for the bridge)
    model: str = ""  # model name on that worker (required for the bridge)
    min_confidence: float = 0.5
    labels: dict[str, str] = field(default_factory=dict)  # model label -> GenMOS object id (default: same)
    box_percentiles: tuple[float, float] = (10.0, 90.0)  # robust extents of the depth points in a box
    depth_band_m: float = 0.25  # keep box points within this of the median depth (drops background)
    center_fraction: float = 0.5  # the median depth is taken over this central part of the box
    min_depth_pixels: int = 5  # fewer valid depth pixels in a box -> label-only detection
    min_box_size_m: float = 0.05


@dataclass(frozen=True)
class MotionSettings:
    """Body + arm moves. Distances in metres, body frame x forward; times in seconds."""

    stand_distance_m: float = 0.8  # horizontal distance body origin -> hand goal when standing to look
    shoulder_offset_m: tuple[float, float, float] = (0.29, 0.0, 0.22)  # arm base in the body frame
    arm_reach_m: float = 0.95  # hand goals farther than this from the shoulder are unreachable
    max_walk_m: float = 6.0  # refuse stand poses farther than this from the current body position
    body_height_m: float = 0.0  # relative to the nominal stand height
    arm_move_s: float = 2.0  # least duration of the hand trajectory (longer while the body walks)
    move_timeout_s: float = 30.0  # give up waiting for the body + arm to arrive
    feedback_interval_s: float = 0.1
    max_linear_speed: float = 0.5  # m/s, walking speed limit
    max_angular_speed: float = 0.8  # rad/s


@dataclass(frozen=True)
class SpotSettings:
    """Connection, power, frames and the sub-sections; defaults are the real robot's."""

    robot_id: str | None = None  # agent id on the server (default: the program name)
    port: int = 443  # the robot's secure gRPC port
    ca_cert: str | None = None  # PEM file of the robot CA; None = the CA bundled with the SDK
    client_name: str = "genmos-spot"
    rpc_timeout_s: float = 10.0
    time_sync_timeout_s: float = 5.0
    power_on: bool = False  # power the motors on (and stand) at start; else the operator does
    power_off_at_exit: bool = False  # safe power off (sit, then motors off) when the client exits
    stop_retry_s: float = 5.0  # keep retrying the stop command this long when the connection fails
    world_frame: str = "vision"
    hand_frame: str = "hand"
    body_frame: str = "body"
    hand: HandSettings = field(default_factory=HandSettings)
    cloud: CloudSettings = field(default_factory=CloudSettings)
    detector: DetectorSettings = field(default_factory=DetectorSettings)
    motion: MotionSettings = field(default_factory=MotionSettings)
    find_gripper: bool = True  # signal a Find by opening and closing the gripper (the thesis' signal)


_POSITIVE = {
    "port", "rpc_timeout_s", "time_sync_timeout_s", "stop_retry_s", "max_depth_m", "stride",
    "arm_reach_m", "max_walk_m", "arm_move_s", "move_timeout_s", "feedback_interval_s",
    "max_linear_speed", "max_angular_speed", "min_box_size_m", "depth_band_m", "stand_distance_m",
    "center_fraction",
}


def parse_settings(section: dict | None) -> SpotSettings:
    """The ``spot:`` mapping -> SpotSettings (missing keys take the defaults)."""
    s = _build(SpotSettings, section or {}, "spot")
    if s.detector.type not in ("network_compute_bridge", "none"):
        raise SettingsError(f"spot.detector.type must be network_compute_bridge or none, got {s.detector.type!r}")
    if s.detector.type == "network_compute_bridge" and not (s.detector.service and s.detector.model):
        raise SettingsError(
            "spot.detector: the network compute bridge needs `service` (the worker's directory name) and "
            "`model`; list them with the SDK example network_compute_bridge/identify_object.py --model-list, "
            "or set detector.type: none")
    if s.hand.color_format not in ("raw", "jpeg"):
        raise SettingsError(f"spot.hand.color_format must be raw or jpeg, got {s.hand.color_format!r}")
    lo, hi = s.detector.box_percentiles
    if not 0 <= lo < hi <= 100:
        raise SettingsError(f"spot.detector.box_percentiles must be 0 <= lo < hi <= 100, got {[lo, hi]}")
    if s.detector.center_fraction > 1:
        raise SettingsError("spot.detector.center_fraction must be in (0, 1]")
    if not s.cloud.min_depth_m < s.cloud.max_depth_m:
        raise SettingsError("spot.cloud.min_depth_m must be below max_depth_m")
    return s


def _build(cls, data: Any, path: str):
    if not isinstance(data, dict):
        raise SettingsError(f"{path} must be a mapping, got {type(data).__name__}")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise SettingsError(f"{path}: unknown key(s) {unknown}; known: {sorted(names)}")
    kwargs = {k: _value(hints[k], v, f"{path}.{k}") for k, v in data.items()}
    return cls(**kwargs)


def _value(tp, v, path: str):
    key = path.rsplit(".", 1)[-1]
    if is_dataclass(tp):
        return _build(tp, v if v is not None else {}, path)
    origin, args = get_origin(tp), get_args(tp)
    if origin is not None and type(None) in args:  # Optional[X]
        if v is None:
            return None
        tp = next(a for a in args if a is not type(None))
        origin, args = get_origin(tp), get_args(tp)
    if tp is bool:
        if not isinstance(v, bool):
            raise SettingsError(f"{path} must be true or false, got {v!r}")
        return v
    if tp in (int, float):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (tp is int and not isinstance(v, int)):
            raise SettingsError(f"{path} must be a number{' (integer)' if tp is int else ''}, got {v!r}")
        if not math.isfinite(v):
            raise SettingsError(f"{path} must be finite, got {v!r}")
        if key in _POSITIVE and v <= 0:
            raise SettingsError(f"{path} must be > 0, got {v!r}")
        if v < 0 and key not in ("shoulder_offset_m",):
            raise SettingsError(f"{path} must be >= 0, got {v!r}")
        return tp(v)
    if tp is str:
        if not isinstance(v, str):
            raise SettingsError(f"{path} must be a string, got {v!r}")
        return v
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise SettingsError(f"{path} must be a list, got {v!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], x, f"{path}[{i}]") for i, x in enumerate(v))
        if len(v) != len(args):
            raise SettingsError(f"{path} must have {len(args)} entries, got {len(v)}")
        if key == "shoulder_offset_m":
            return tuple(_signed(x, f"{path}[{i}]") for i, x in enumerate(v))
        return tuple(_value(a, x, f"{path}[{i}]") for i, (a, x) in enumerate(zip(args, v)))
    if origin is dict:
        if not isinstance(v, dict) or not all(isinstance(a, str) and isinstance(b, str) for a, b in v.items()):
            raise SettingsError(f"{path} must map strings to strings, got {v!r}")
        return dict(v)
    raise SettingsError(f"{path}: unsupported setting type {tp}")  # pragma: no cover - schema bug


def _signed(x, path: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise SettingsError(f"{path} must be a finite number, got {x!r}")
    return float(x)
