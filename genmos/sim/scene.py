"""Simulated scenes: the YAML format version 1 of DESIGN.md ("Simulated scenes"), with the optional
keys of docs/simulator.md (robot base, clearance, Find tolerance, the agent's detector, ``extends``).

:func:`load_scene` parses and validates a scene file. Every error is a
:class:`SceneError` whose message names the file, the YAML line and the bad
key (``two-tables.yaml:12: objects[1].size: ...``). :func:`place_objects`
draws the true object positions of one trial from its seed.

Frames and units: world frame, meters, z up; yaw/pitch in degrees (yaw about
world z from +x, positive pitch looks down).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from genmos.errors import InvalidConfigError

FORMAT_VERSION = 1
_EPS = 1e-9
_REPO = Path(__file__).resolve().parents[2]
DATA_PREFIX = "$GENMOS_DATA/"


def shared_data_dir() -> Path:
    """Where ``$GENMOS_DATA/`` paths point: env ``GENMOS_DATA``, else ``<repo>/../shared/data``."""
    env = os.environ.get("GENMOS_DATA")
    return Path(env) if env else _REPO.parent / "shared" / "data"


class SceneError(InvalidConfigError):
    """A scene file does not validate; the message names the file, line and key."""


class SceneDataMissing(SceneError):
    """A file the scene refers to (``environment_cloud``, ``extends``) does not exist (e.g. shared data absent)."""


@dataclass(frozen=True)
class CameraSpec:
    """Depth camera + detector frustum: horizontal ``fov_deg``, ``aspect`` = w / h, ``near``/``far`` depth in m."""

    fov_deg: float = 60.0
    aspect: float = 1.0
    near: float = 0.2
    far: float = 2.0


@dataclass(frozen=True)
class Obstacle:
    """An axis-aligned solid box (world frame)."""

    name: str
    min: tuple[float, float, float]
    max: tuple[float, float, float]


@dataclass(frozen=True)
class ObjectSpec:
    """A target: exactly one of ``position`` (fixed), ``positions`` (trial k uses k mod len) or ``place``."""

    id: str
    size: tuple[float, float, float]
    position: tuple[float, float, float] | None = None
    positions: tuple[tuple[float, float, float], ...] | None = None
    place: str | None = None  # "surface" | "free"


@dataclass(frozen=True)
class DetectorSpec:
    """Simulated detector: per-look rates, boxes or label-only, occlusion-aware or not."""

    true_positive: float = 0.9
    false_positive: float = 0.0
    boxes: bool = True
    occlusion: bool = True


@dataclass(frozen=True)
class BaseSpec:
    """How the camera moves. ``free``: a free-flying camera (an arm's workspace; any collision-free 3D
    path in the reach box). ``mobile``: the camera rides a base, a vertical cylinder of ``radius`` from
    ``floor`` to ``height`` (m) that drives on the floor around every obstacle reaching into that
    height band; the camera's height changes along a mast within ``robot.reach``."""

    type: str = "free"  # "free" | "mobile"
    radius: float = 0.25
    height: float = 0.5
    floor: float = 0.0


@dataclass(frozen=True)
class AgentDetectorSpec:
    """The detector rates the agent is told (a miscalibrated model); None fields = the true rates."""

    true_positive: float | None = None
    false_positive: float | None = None


@dataclass(frozen=True)
class Scene:
    """A validated scene (format version 1). ``environment_cloud`` is the loaded (N, 3) float32 cloud or None."""

    name: str
    path: Path | None
    region_center: tuple[float, float, float]
    region_size: tuple[float, float, float]
    start_position: tuple[float, float, float]
    start_yaw_deg: float
    start_pitch_deg: float
    camera: CameraSpec
    linear_speed: float
    angular_speed: float
    reach_min: tuple[float, float, float]
    reach_max: tuple[float, float, float]
    obstacles: tuple[Obstacle, ...]
    objects: tuple[ObjectSpec, ...]
    detector: DetectorSpec
    budget_s: float
    environment_cloud: np.ndarray | None = field(default=None, compare=False, repr=False)
    environment_cloud_path: Path | None = None
    base: BaseSpec = BaseSpec()
    clearance: float = 0.02  # m, between the camera (or base) and every obstacle along a path
    path_res: float = 0.1  # m, cell edge of the motion planner's grid
    find_tolerance: float | None = None  # m the target's box grows for a correct Find; None = one octree cell
    agent_detector: AgentDetectorSpec = AgentDetectorSpec()
    comment: str = ""  # the scene file's leading comment block (what makes it hard)

    @property
    def region_min(self) -> np.ndarray:
        return np.asarray(self.region_center) - 0.5 * np.asarray(self.region_size)

    @property
    def region_max(self) -> np.ndarray:
        return np.asarray(self.region_center) + 0.5 * np.asarray(self.region_size)

    @property
    def object_ids(self) -> list[str]:
        return [o.id for o in self.objects]

    def obstacle_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(B, 3) min and max corners of the obstacle boxes (float64; B may be 0)."""
        if not self.obstacles:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return (
            np.array([o.min for o in self.obstacles], dtype=np.float64),
            np.array([o.max for o in self.obstacles], dtype=np.float64),
        )


# --------------------------------------------------------------------------- parsing helpers
class _Ctx:
    """Source name and a map from key path to YAML line (1-based), from ``yaml.compose``."""

    def __init__(self, source: str, text: str):
        self.source = source
        self.lines: dict[tuple, int] = {}
        try:
            root = yaml.compose(text, Loader=yaml.SafeLoader)
        except yaml.YAMLError as e:
            raise SceneError(f"{source}: not valid YAML: {e}") from None
        if root is not None:
            self._walk(root, ())

    def _walk(self, node: yaml.Node, path: tuple) -> None:
        self.lines.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            seen: set[str] = set()
            for k, v in node.value:
                key = k.value if isinstance(k, yaml.ScalarNode) else str(k.value)
                if key in seen:  # yaml.safe_load would silently keep the last one
                    raise SceneError(f"{self.source}:{k.start_mark.line + 1}: {_path_str(path + (key,))}: "
                                     "duplicate key")
                seen.add(key)
                self.lines[path + (key,)] = k.start_mark.line + 1
                self._walk(v, path + (key,))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                self._walk(v, path + (i,))

    def error(self, path: tuple, msg: str) -> SceneError:
        p = path
        while p not in self.lines and p:
            p = p[:-1]
        line = self.lines.get(p, 1)
        return SceneError(f"{self.source}:{line}: {_path_str(path) or '<root>'}: {msg}")


def _path_str(path: tuple) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _mapping(ctx: _Ctx, value, path: tuple, allowed: set[str], required: set[str] = frozenset()) -> dict:
    if not isinstance(value, dict):
        raise ctx.error(path, f"must be a mapping, got {type(value).__name__}")
    for k in value:
        if k not in allowed:
            raise ctx.error(path + (k,), f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in sorted(required):
        if k not in value:
            raise ctx.error(path, f"missing required key '{k}'")
    return value


def _number(ctx: _Ctx, value, path: tuple, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, hi_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ctx.error(path, f"must be a finite number, got {value!r}")
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v <= lo)):
        raise ctx.error(path, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and (v > hi or (hi_open and v >= hi)):
        raise ctx.error(path, f"must be {'<' if hi_open else '<='} {hi}, got {v}")
    return v


def _vec3(ctx: _Ctx, value, path: tuple, positive: bool = False) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ctx.error(path, f"must be a list of 3 numbers, got {value!r}")
    v = tuple(_number(ctx, x, path + (i,), lo=0.0 if positive else None, lo_open=positive)
              for i, x in enumerate(value))
    return v  # type: ignore[return-value]


def _bool(ctx: _Ctx, value, path: tuple) -> bool:
    if not isinstance(value, bool):
        raise ctx.error(path, f"must be true or false, got {value!r}")
    return value


def _string(ctx: _Ctx, value, path: tuple) -> str:
    if not isinstance(value, str) or not value:
        raise ctx.error(path, f"must be a non-empty string, got {value!r}")
    return value


def _resolve(ctx: _Ctx, path_value: str, base: Path | None, key_path: tuple) -> Path:
    """A referenced file: ``$GENMOS_DATA/...`` (see :func:`shared_data_dir`), absolute, or relative to the
    scene file. SceneDataMissing when it does not exist."""
    if path_value.startswith(DATA_PREFIX):
        p = shared_data_dir() / path_value[len(DATA_PREFIX):]
    else:
        p = Path(path_value)
        if not p.is_absolute() and base is not None:
            p = base / p
    if not p.exists():
        e = ctx.error(key_path, f"file not found: {p}")
        raise SceneDataMissing(str(e))
    return p


def _load_cloud(ctx: _Ctx, path_value: str, base: Path | None, key_path: tuple) -> tuple[np.ndarray, Path]:
    p = _resolve(ctx, path_value, base, key_path)
    suffix = p.suffix.lower()
    try:
        if suffix == ".npy":
            pts = np.load(p, allow_pickle=False)
        elif suffix in (".ply", ".pcd"):
            import open3d as o3d  # only for these formats

            pts = np.asarray(o3d.io.read_point_cloud(str(p)).points)
        else:
            raise ctx.error(key_path, f"unsupported cloud format '{suffix}' (use .npy, .ply or .pcd)")
    except SceneError:
        raise
    except Exception as e:  # noqa: BLE001 - a broken file is a scene error, not a crash
        raise ctx.error(key_path, f"cannot read {p}: {e}") from None
    pts = np.asarray(pts)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ctx.error(key_path, f"{p} must hold an (N, 3) array with N > 0, got shape {pts.shape}")
    pts = pts.astype(np.float32)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise ctx.error(key_path, f"{p} holds no finite points")
    return pts, p


# --------------------------------------------------------------------------- loader
_TOP_KEYS = {"version", "name", "region", "robot", "obstacles", "environment_cloud", "objects", "detector", "budget_s",
             "find_tolerance", "agent_detector", "extends"}


def _leading_comment(text: str) -> str:
    """The comment lines of a scene file before its first key after ``name`` (joined, '#' stripped)."""
    out = []
    for ln in text.splitlines():
        t = ln.strip()
        if t.startswith("#"):
            out.append(t.lstrip("#").strip())
        elif t and not t.startswith(("version", "name")) and out:
            break
    return " ".join(x for x in out if x)


def _merge_base(ctx: _Ctx, data: dict, base_dir: Path | None) -> dict:
    """``extends: FILE``: FILE's top-level keys, each replaced wholesale by this file's (FILE validated first;
    its relative ``environment_cloud`` is resolved against FILE's folder)."""
    ref = _string(ctx, data["extends"], ("extends",))
    path = _resolve(ctx, ref, base_dir, ("extends",))
    load_scene(path)  # a broken base reports its own file and line
    btext = path.read_text()
    _Ctx(str(path), btext)
    bdata = yaml.safe_load(btext)
    if "extends" in bdata:
        raise ctx.error(("extends",), f"{path} itself uses extends (one level only)")
    if bdata.get("environment_cloud") is not None:
        cloud = str(bdata["environment_cloud"])
        if not cloud.startswith(DATA_PREFIX) and not Path(cloud).is_absolute():
            bdata["environment_cloud"] = str(path.resolve().parent / cloud)
    bdata.pop("name", None)  # the name is this file's (its stem by default)
    merged = {**bdata, **{k: v for k, v in data.items() if k != "extends"}}
    line = ctx.lines.get(("extends",), 1)
    for k in merged:
        if k not in data:
            ctx.lines[(k,)] = line  # an inherited key's errors point at the extends line
    return merged


def load_scene(source: str | Path, text: str | None = None) -> Scene:
    """Load and validate a scene from a file path (or from ``text``, with ``source`` naming it).

    ``environment_cloud`` is resolved relative to the scene file. Raises SceneError
    naming the file, line and key of the first problem found.
    """
    base: Path | None = None
    if text is None:
        path = Path(source)
        if not path.exists():
            raise SceneError(f"{path}: scene file not found")
        text = path.read_text()
        base = path.resolve().parent
        name_src = str(path)
        scene_path: Path | None = path.resolve()
    else:
        name_src = str(source)
        scene_path = None
    ctx = _Ctx(name_src, text)
    data = yaml.safe_load(text)
    data = _mapping(ctx, data, (), _TOP_KEYS)
    if "extends" in data:
        data = _merge_base(ctx, data, base)
    for k in ("version", "region", "robot", "objects"):
        if k not in data:
            raise ctx.error((), f"missing required key '{k}'")

    version = data["version"]
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise ctx.error(("version",), f"unsupported scene format version {version!r} (expected {FORMAT_VERSION})")
    name = _string(ctx, data.get("name", Path(name_src).stem), ("name",))

    region = _mapping(ctx, data["region"], ("region",), {"center", "size"}, {"center", "size"})
    center = _vec3(ctx, region["center"], ("region", "center"))
    size = _vec3(ctx, region["size"], ("region", "size"), positive=True)
    rmin = np.asarray(center) - 0.5 * np.asarray(size)
    rmax = np.asarray(center) + 0.5 * np.asarray(size)

    robot = _mapping(ctx, data["robot"], ("robot",), {"start", "camera", "speed", "reach", "base", "clearance",
                                                       "path_res"}, {"start"})
    start = _mapping(ctx, robot["start"], ("robot", "start"), {"position", "yaw_deg", "pitch_deg"}, {"position"})
    start_pos = _vec3(ctx, start["position"], ("robot", "start", "position"))
    yaw = _number(ctx, start.get("yaw_deg", 0.0), ("robot", "start", "yaw_deg"))
    pitch = _number(ctx, start.get("pitch_deg", 0.0), ("robot", "start", "pitch_deg"), lo=-90, hi=90)

    cam = _mapping(ctx, robot.get("camera", {}), ("robot", "camera"), {"fov_deg", "aspect", "near", "far"})
    cp = ("robot", "camera")
    camera = CameraSpec(
        fov_deg=_number(ctx, cam.get("fov_deg", 60.0), cp + ("fov_deg",), lo=0, hi=180, lo_open=True, hi_open=True),
        aspect=_number(ctx, cam.get("aspect", 1.0), cp + ("aspect",), lo=0, lo_open=True),
        near=_number(ctx, cam.get("near", 0.2), cp + ("near",), lo=0),
        far=_number(ctx, cam.get("far", 2.0), cp + ("far",), lo=0, lo_open=True),
    )
    if camera.far <= camera.near:
        raise ctx.error(cp + ("far",), f"must be greater than near ({camera.near}), got {camera.far}")

    speed = _mapping(ctx, robot.get("speed", {}), ("robot", "speed"), {"linear", "angular"})
    linear = _number(ctx, speed.get("linear", 1.0), ("robot", "speed", "linear"), lo=0, lo_open=True)
    angular = _number(ctx, speed.get("angular", 0.87), ("robot", "speed", "angular"), lo=0, lo_open=True)

    if "reach" in robot:
        reach = _mapping(ctx, robot["reach"], ("robot", "reach"), {"min", "max"}, {"min", "max"})
        reach_min = _vec3(ctx, reach["min"], ("robot", "reach", "min"))
        reach_max = _vec3(ctx, reach["max"], ("robot", "reach", "max"))
        if any(a >= b for a, b in zip(reach_min, reach_max)):
            raise ctx.error(("robot", "reach", "max"), "must be above reach.min on every axis")
    else:
        reach_min, reach_max = tuple(map(float, rmin)), tuple(map(float, rmax))

    bp = ("robot", "base")
    raw_base = robot.get("base", {})
    if isinstance(raw_base, str):
        raw_base = {"type": raw_base}
    bmap = _mapping(ctx, raw_base, bp, {"type", "radius", "height", "floor"})
    btype = bmap.get("type", "free")
    if btype not in ("free", "mobile"):
        raise ctx.error(bp + ("type",), f"must be 'free' or 'mobile', got {btype!r}")
    base_spec = BaseSpec(
        type=btype,
        radius=_number(ctx, bmap.get("radius", 0.25), bp + ("radius",), lo=0),
        height=_number(ctx, bmap.get("height", 0.5), bp + ("height",)),
        floor=_number(ctx, bmap.get("floor", 0.0), bp + ("floor",)),
    )
    if base_spec.height <= base_spec.floor:
        raise ctx.error(bp + ("height",), f"must be above base.floor ({base_spec.floor}), got {base_spec.height}")
    clearance = _number(ctx, robot.get("clearance", 0.02), ("robot", "clearance"), lo=0)
    path_res = _number(ctx, robot.get("path_res", 0.1), ("robot", "path_res"), lo=0.01)

    obstacles: list[Obstacle] = []
    raw_obs = data.get("obstacles")
    raw_obs = [] if raw_obs is None else raw_obs
    if not isinstance(raw_obs, list):
        raise ctx.error(("obstacles",), "must be a list of boxes")
    for i, ob in enumerate(raw_obs):
        p = ("obstacles", i)
        ob = _mapping(ctx, ob, p, {"name", "min", "max"}, {"min", "max"})
        bmin = _vec3(ctx, ob["min"], p + ("min",))
        bmax = _vec3(ctx, ob["max"], p + ("max",))
        if any(a >= b for a, b in zip(bmin, bmax)):
            raise ctx.error(p + ("max",), f"must be above min on every axis, got min {list(bmin)} max {list(bmax)}")
        obstacles.append(Obstacle(_string(ctx, ob.get("name", f"box{i}"), p + ("name",)), bmin, bmax))

    cloud = cloud_path = None
    if data.get("environment_cloud") is not None:
        cloud, cloud_path = _load_cloud(
            ctx, _string(ctx, data["environment_cloud"], ("environment_cloud",)), base, ("environment_cloud",)
        )

    raw_objects = data["objects"]
    if not isinstance(raw_objects, list) or not raw_objects:
        raise ctx.error(("objects",), "must be a non-empty list of targets")
    objects: list[ObjectSpec] = []
    seen: set[str] = set()
    for i, ob in enumerate(raw_objects):
        p = ("objects", i)
        ob = _mapping(ctx, ob, p, {"id", "size", "position", "positions", "place"}, {"id", "size"})
        oid = _string(ctx, str(ob["id"]) if isinstance(ob["id"], (int, str)) else ob["id"], p + ("id",))
        if oid in seen:
            raise ctx.error(p + ("id",), f"duplicate object id '{oid}'")
        seen.add(oid)
        s = ob["size"]
        if isinstance(s, (int, float)) and not isinstance(s, bool):
            e = _number(ctx, s, p + ("size",), lo=0, lo_open=True)
            osize = (e, e, e)
        else:
            osize = _vec3(ctx, s, p + ("size",), positive=True)
        given = [k for k in ("position", "positions", "place") if k in ob]
        if len(given) != 1:
            raise ctx.error(p, f"give exactly one of position, positions, place (got {given or 'none'})")
        spec = ObjectSpec(id=oid, size=osize)
        if "position" in ob:
            spec = ObjectSpec(oid, osize, position=_vec3(ctx, ob["position"], p + ("position",)))
        elif "positions" in ob:
            pl = ob["positions"]
            if not isinstance(pl, list) or not pl:
                raise ctx.error(p + ("positions",), "must be a non-empty list of [x, y, z]")
            spec = ObjectSpec(oid, osize, positions=tuple(_vec3(ctx, v, p + ("positions", j)) for j, v in enumerate(pl)))
        else:
            if ob["place"] not in ("surface", "free"):
                raise ctx.error(p + ("place",), f"must be 'surface' or 'free', got {ob['place']!r}")
            spec = ObjectSpec(oid, osize, place=ob["place"])
        fixed = [spec.position] if spec.position is not None else list(spec.positions or ())
        for j, c in enumerate(fixed):
            if np.any(np.asarray(c) < rmin - _EPS) or np.any(np.asarray(c) > rmax + _EPS):
                key = p + (("position",) if spec.position is not None else ("positions", j))
                raise ctx.error(key, f"{list(c)} is outside the search region (min {rmin.tolist()}, "
                                     f"max {rmax.tolist()}): the target could never be found")
        objects.append(spec)

    det = _mapping(ctx, data.get("detector", {}), ("detector",), {"true_positive", "false_positive", "boxes", "occlusion"})
    dp = ("detector",)
    detector = DetectorSpec(
        true_positive=_number(ctx, det.get("true_positive", 0.9), dp + ("true_positive",), lo=0, hi=1),
        false_positive=_number(ctx, det.get("false_positive", 0.0), dp + ("false_positive",), lo=0, hi=1, hi_open=True),
        boxes=_bool(ctx, det.get("boxes", True), dp + ("boxes",)),
        occlusion=_bool(ctx, det.get("occlusion", True), dp + ("occlusion",)),
    )
    budget = _number(ctx, data.get("budget_s", 180.0), ("budget_s",), lo=0, lo_open=True)
    tol = data.get("find_tolerance")
    tol = None if tol is None else _number(ctx, tol, ("find_tolerance",), lo=0)
    ad = _mapping(ctx, data.get("agent_detector") or {}, ("agent_detector",), {"true_positive", "false_positive"})
    ap = ("agent_detector",)
    agent_det = AgentDetectorSpec(
        true_positive=None if ad.get("true_positive") is None else _number(
            ctx, ad["true_positive"], ap + ("true_positive",), lo=0, hi=1),
        false_positive=None if ad.get("false_positive") is None else _number(
            ctx, ad["false_positive"], ap + ("false_positive",), lo=0, hi=1, hi_open=True),
    )

    return Scene(
        name=name, path=scene_path, region_center=center, region_size=size,
        start_position=start_pos, start_yaw_deg=yaw, start_pitch_deg=pitch, camera=camera,
        linear_speed=linear, angular_speed=angular, reach_min=reach_min, reach_max=reach_max,
        obstacles=tuple(obstacles), objects=tuple(objects), detector=detector, budget_s=budget,
        environment_cloud=cloud, environment_cloud_path=cloud_path, base=base_spec, clearance=clearance,
        path_res=path_res, find_tolerance=tol, agent_detector=agent_det, comment=_leading_comment(text),
    )


# placement lives in its own module; re-exported here for the callers that load and place together
from genmos.sim.placement import place_objects  # noqa: F401
