"""Agent configuration schema (the YAML that CreateAgent carries).

Every key has a default and a one-line description; unknown keys and
out-of-range values are errors that name the key (``InvalidConfigError``).
Units: meters, degrees where the key says ``_deg``, seconds. Frames: world
(z up). Keys follow the thesis' parameter table ("Example Configuration
Parameters"). Load with :func:`load_agent_config` (YAML text or a dict).
"""

from __future__ import annotations

from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from genmos.errors import InvalidConfigError

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf name their key


def _positive_vec3(v: Vec3, name: str) -> Vec3:
    if any(not (x > 0) for x in v):
        raise ValueError(f"{name} entries must all be > 0, got {list(v)}")
    return v


class SearchRegionConfig(_Strict):
    """The search region box and its octree (thesis: octree_size, res, region_size, center)."""

    octree_size: int = Field(32, description="octree cells per side (power of two, 2..128)")
    res: float = Field(0.1, gt=0, le=10.0, description="edge length of one ground cell, m")
    region_size: Vec3 = Field((3.2, 3.2, 2.4), description="search region box (w, l, h), m")
    center: Vec3 | None = Field(
        None, description="region center, world m; null = the camera position at the first UpdateSearchRegion"
    )
    rotation: Quat = Field((0.0, 0.0, 0.0, 1.0), description="region box orientation, quaternion (x, y, z, w)")
    prior_from_occupancy: bool = Field(
        True, description="objects without an explicit prior get the occupancy-based prior"
    )
    occupancy_fill_height: bool = Field(
        False, description="count the space below obstacles as occupied (search space under tables)"
    )
    inflation: float = Field(0.1, ge=0, le=5.0, description="obstacle inflation radius for view positions, m")

    @field_validator("octree_size")
    @classmethod
    def _power_of_two(cls, v: int) -> int:
        if v < 2 or v > 128 or v & (v - 1):
            raise ValueError(f"octree_size must be a power of two in 2..128, got {v}")
        return v

    @field_validator("region_size")
    @classmethod
    def _region_positive(cls, v: Vec3) -> Vec3:
        return _positive_vec3(v, "region_size")


class UniformPrior(_Strict):
    type: Literal["uniform"] = "uniform"


class OccupancyPrior(_Strict):
    type: Literal["occupancy"] = "occupancy"
    level: int = Field(2, ge=0, le=7, description="octree level whose occupied nodes get extra mass (thesis: 2)")
    weight: float = Field(100.0, gt=0, description="value factor of an occupied node: weight x (2^level)^3")


class PriorBox(_Strict):
    center: Vec3 = Field(description="box center, world m")
    size: Vec3 = Field(description="box edge lengths, m")
    weight: float = Field(1.0, gt=0, description="relative weight of each ground cell inside the box")

    @field_validator("size")
    @classmethod
    def _size_positive(cls, v: Vec3) -> Vec3:
        return _positive_vec3(v, "size")


class BoxesPrior(_Strict):
    type: Literal["boxes"] = "boxes"
    boxes: list[PriorBox] = Field(min_length=1, description="boxes with weights; cells outside get weight 1")


class GroundtruthPrior(_Strict):
    type: Literal["groundtruth"] = "groundtruth"
    position: Vec3 = Field(description="true object position, world m (benchmarks only)")


Prior = Annotated[
    UniformPrior | OccupancyPrior | BoxesPrior | GroundtruthPrior, Field(discriminator="type")
]


class ObjectConfig(_Strict):
    """One target object."""

    id: str = Field(min_length=1, description="object id, also the detection label")
    size: float | Vec3 = Field(0.1, description="object size: cube edge or (x, y, z), m")
    prior: Prior | None = Field(
        None, description="prior over the location; null = occupancy if prior_from_occupancy else uniform"
    )


class DetectorConfig(_Strict):
    """Camera and detection model for one object (thesis: alpha, beta).

    Either ``alpha``/``beta`` directly, or ``true_positive``/``false_positive``
    rates, from which alpha = TP / max(FP, 1e-5) and beta = (1 - TP) / (1 - FP)
    (likelihood ratios against "object not there").
    """

    fov_deg: float = Field(60.0, gt=0, lt=180, description="horizontal field of view, degrees")
    aspect: float = Field(1.0, gt=0, le=10, description="width / height of the image")
    near: float = Field(0.2, ge=0, description="near plane distance, m")
    far: float = Field(2.0, gt=0, description="far plane distance, m")
    alpha: float | None = Field(None, ge=0, description="Pr(label i | object in voxel, visible), unnormalized")
    beta: float | None = Field(None, ge=0, description="Pr(free | object in voxel, visible), unnormalized")
    true_positive: float | None = Field(None, ge=0, le=1, description="detection rate of a visible target")
    false_positive: float | None = Field(None, ge=0, lt=1, description="rate of spurious detections")
    occlusion: bool = Field(
        True, description="occupied voxels block the view; false = all of the frustum is seen (thesis sim setting)"
    )

    @model_validator(mode="after")
    def _check(self) -> DetectorConfig:
        if self.far <= self.near:
            raise ValueError(f"far ({self.far}) must be greater than near ({self.near})")
        has_ab = self.alpha is not None or self.beta is not None
        has_rates = self.true_positive is not None or self.false_positive is not None
        if has_ab and has_rates:
            raise ValueError("give either alpha/beta or true_positive/false_positive, not both")
        return self

    def likelihoods(self) -> tuple[float, float]:
        """(alpha, beta) of the detection model; defaults alpha 1e5, beta 0.1."""
        if self.true_positive is not None or self.false_positive is not None:
            tp = 0.9 if self.true_positive is None else self.true_positive
            fp = 0.0 if self.false_positive is None else self.false_positive
            return tp / max(fp, 1e-5), (1.0 - tp) / (1.0 - fp)
        return (1e5 if self.alpha is None else self.alpha, 0.1 if self.beta is None else self.beta)


class ViewGraphConfig(_Strict):
    """Belief-based view position graph (thesis: num_nodes, sep)."""

    num_nodes: int = Field(10, ge=1, le=200, description="view positions kept, besides the robot's own")
    sep: float = Field(0.4, ge=0, description="minimum separation between nodes, m")
    min_degree: int = Field(2, ge=1, description="minimum edges per node (when enough nodes exist)")
    max_degree: int = Field(4, ge=1, description="maximum edges per node")
    num_candidates: int = Field(400, ge=1, le=100000, description="candidate positions sampled per graph")
    score_level: int = Field(2, ge=0, le=7, description="belief level queried to score a node")
    resample_threshold: float = Field(
        0.4, ge=0, le=1, description="resample when the belief mass covered by the nodes falls below this"
    )
    reach_min: Vec3 | None = Field(None, description="reachable box min corner for the camera, world m")
    reach_max: Vec3 | None = Field(None, description="reachable box max corner for the camera, world m")

    @model_validator(mode="after")
    def _check(self) -> ViewGraphConfig:
        if self.min_degree > self.max_degree:
            raise ValueError(f"min_degree ({self.min_degree}) > max_degree ({self.max_degree})")
        if (self.reach_min is None) != (self.reach_max is None):
            raise ValueError("give both reach_min and reach_max, or neither")
        if self.reach_min is not None and any(a >= b for a, b in zip(self.reach_min, self.reach_max)):
            raise ValueError("reach_min must be below reach_max on every axis")
        return self


class RewardConfig(_Strict):
    """Rewards of the 3D-MOS POMDP, in one unit: a second of robot motion costs ``cost_per_s``.

    Move reward = -(step_cost + cost_per_s x (meters / motion.linear_speed + radians /
    motion.angular_speed)); Find = r_find_correct per newly found object (r_find_wrong if
    none) - step_cost.
    """

    r_find_correct: float = Field(100.0, gt=0, description="reward per newly found object on Find")
    r_find_wrong: float = Field(-100.0, lt=0, description="reward of a Find that finds nothing")
    step_cost: float = Field(1.0, ge=0, description="fixed cost of any action (deciding and observing)")
    cost_per_s: float = Field(1.0, ge=0, description="Move cost per second of motion (at the motion.* speeds)")


class MotionConfig(_Strict):
    """How fast the robot moves its camera; the planner prices Moves in seconds with these.

    Set them to the robot's real (or the simulator's) speeds: translation in m/s, rotation in
    rad/s of the angle between the two camera orientations (geodesic on SO(3)).
    """

    linear_speed: float = Field(1.0, gt=0, le=100, description="camera translation speed, m/s")
    angular_speed: float = Field(0.87, gt=0, le=100, description="camera rotation speed, rad/s")


class PlannerConfig(_Strict):
    """Planner type and hyper-parameters (CreatePlanner may override them).

    Budget (``pouct``, ``mr-pouct``): at most ``num_sims`` simulations when > 0 (deterministic
    under the seed), else at most ``planning_time`` s. With ``stop_stable`` > 0 the search
    stops early at a checkpoint (every ``check_sims`` simulations, after ``min_sims``) once
    the same root action has been clear for ``stop_stable`` checkpoints in a row: highest
    value, most visits, and a value at least ``stop_gap x reward.r_find_correct`` above the
    runner-up's. Clear steps cost little, balanced ones use the budget.
    """

    type: Literal["pouct", "greedy", "random", "mr-pouct"] = Field(
        "pouct", description="planner name in the registry"
    )
    planning_time: float = Field(0.5, gt=0, le=600, description="maximum time per PlanAction, s")
    num_sims: int = Field(0, ge=0, description="maximum simulations per PlanAction; > 0 overrides planning_time")
    min_sims: int = Field(128, ge=1, description="simulations always run before an early stop")
    check_sims: int = Field(64, ge=1, le=100000, description="simulations between early-stop checkpoints")
    stop_stable: int = Field(
        2, ge=0, le=1000, description="checkpoints in a row with the same clear best action to stop; 0 = full budget"
    )
    stop_gap: float = Field(
        0.1, ge=0, le=100, description="value lead over the runner-up that makes an action clear, x r_find_correct"
    )
    max_depth: int = Field(10, ge=1, le=200, description="POUCT search depth")
    discount: float = Field(0.95, gt=0, le=1, description="discount factor")
    exploration_const: float = Field(100.0, ge=0, description="UCB1 exploration constant")
    rollout_policy: Literal["heuristic", "random", "target"] = Field(
        "target", description="POUCT rollout policy (target reads the sampled target cells, heuristic does not)"
    )
    find_facing_tol_deg: float | None = Field(
        None, gt=0, le=180, description="Find also requires the target within this angle of the view axis"
    )
    find_needs_detection: bool = Field(
        True, description="POUCT's Find is legal only right after an observation that detected a target"
    )
    move_to: Literal["all", "neighbors"] = Field(
        "neighbors", description="POUCT Move targets: the node's graph neighbours (thesis), or every graph node"
    )
    look_directions: int = Field(3, ge=1, le=16, description="belief-chosen look directions per view position")
    mr_levels: tuple[int, ...] = Field(
        (0, 1, 2), min_length=1, max_length=8, description="octree levels of MR-POUCT's abstract problems"
    )

    @field_validator("mr_levels")
    @classmethod
    def _levels(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if any(not (0 <= x <= 7) for x in v) or len(set(v)) != len(v):
            raise ValueError(f"mr_levels must be distinct octree levels in 0..7, got {list(v)}")
        return tuple(sorted(v))


class AgentConfig(_Strict):
    """Everything CreateAgent needs for one robot."""

    search_region: SearchRegionConfig = Field(default_factory=SearchRegionConfig)
    objects: list[ObjectConfig] = Field(min_length=1, description="target objects")
    detectors: dict[str, DetectorConfig] = Field(
        default_factory=dict, description="detector per object id; missing ids use the defaults"
    )
    view_graph: ViewGraphConfig = Field(default_factory=ViewGraphConfig)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    planner: PlannerConfig = Field(default_factory=PlannerConfig)
    seed: int = Field(0, ge=0, description="seed of the agent's numpy Generator")

    @model_validator(mode="after")
    def _check(self) -> AgentConfig:
        ids = [o.id for o in self.objects]
        if len(set(ids)) != len(ids):
            raise ValueError(f"object ids must be unique, got {ids}")
        unknown = sorted(set(self.detectors) - set(ids))
        if unknown:
            raise ValueError(f"detectors name unknown object ids {unknown}")
        return self

    def detector(self, object_id: str) -> DetectorConfig:
        """The detector of ``object_id`` (defaults when not configured)."""
        return self.detectors.get(object_id, DetectorConfig())


def _format_error(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<root>"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"{key}: {msg}")
    return "invalid agent config: " + "; ".join(parts)


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects a mapping key given twice (PyYAML keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                line = key_node.start_mark.line + 1
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (line {line})", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_agent_config(source: str | dict) -> AgentConfig:
    """Parse and validate an agent config from YAML text or a dict.

    Raises InvalidConfigError with a message naming every bad key.
    """
    if isinstance(source, str):
        try:
            data = yaml.load(source, Loader=_UniqueKeyLoader)  # a SafeLoader
        except yaml.YAMLError as e:
            raise InvalidConfigError(f"agent config is not valid YAML: {e}") from None
    else:
        data = source
    if not isinstance(data, dict):
        raise InvalidConfigError("agent config must be a YAML mapping at the top level")
    try:
        return AgentConfig.model_validate(data)
    except ValidationError as e:
        raise InvalidConfigError(_format_error(e)) from None


def load_planner_config(base: PlannerConfig, overrides: dict) -> PlannerConfig:
    """``base`` with ``overrides`` applied and validated (CreatePlanner)."""
    try:
        return PlannerConfig.model_validate({**base.model_dump(), **overrides})
    except ValidationError as e:
        raise InvalidConfigError(_format_error(e).replace("agent config", "planner config")) from None
