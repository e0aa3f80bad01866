"""Agent configuration schema (the YAML that CreateAgent carries).

Every key has a default and a one-line description; unknown keys and
out-of-range values are errors that name the key (``InvalidConfigError``).
Units: meters, degrees where the key says ``_deg``, seconds. Frames: world
(z up). Keys follow the thesis' parameter table ("Example Configuration
Parameters"). Load with :func:`load_agent_config` (YAML text or a dict).
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)
from scipy.spatial.transform import Rotation

from genmos.errors import InvalidConfigError
from genmos.ids import check_id, one_line, shown

# Strict scalars: a YAML string is never a number, a bool never an int (ints are valid floats).
Float = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Vec3 = tuple[Float, Float, Float]
Quat = tuple[Float, Float, Float, Float]

COORD_MAX = 1.0e4  # |world coordinate| of any configured point, m
LENGTH_MAX = 1.0e3  # any configured length (region, box, object size, ranges), m
WEIGHT_MAX = 1.0e6  # prior weights
REWARD_MAX = 1.0e6  # |reward| and costs
LIKELIHOOD_MAX = 1.0e9  # detector alpha / beta
QUAT_TOLERANCE = 1e-3  # |norm - 1| allowed for a configured rotation
MAX_YAML_NODES = 100_000  # YAML nodes after alias expansion
MAX_INFLATION_WORK = 512  # octree_size x inflation / res: the obstacle dilation costs its cube


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf name their key


def _positive_vec3(v: Vec3, name: str, hi: float = LENGTH_MAX) -> Vec3:
    if any(not (0 < x <= hi) for x in v):
        raise ValueError(f"{name} entries must all be in (0, {hi:g}], got {list(v)}")
    return v


def _point(v: Vec3 | None, name: str) -> Vec3 | None:
    if v is not None and any(abs(x) > COORD_MAX for x in v):
        raise ValueError(f"{name} entries must be within +-{COORD_MAX:g} m, got {list(v)}")
    return v


def _axis_cells(S: int, res: float, half: float) -> list[bool]:
    """Which cells along one grid axis have their center inside [-half, half) (region.region_mask, per axis)."""
    return [-half <= (i + 0.5 - S / 2.0) * res < half for i in range(S)]


class SearchRegionConfig(_Strict):
    """The search region box and its octree (thesis: octree_size, res, region_size, center)."""

    octree_size: Int = Field(32, description="octree cells per side (power of two, 2..128)")
    res: Float = Field(0.1, ge=0.001, le=10.0, description="edge length of one ground cell, m")
    region_size: Vec3 = Field((3.2, 3.2, 2.4), description="search region box (w, l, h), m")
    center: Vec3 | None = Field(
        None, description="region center, world m; null = the camera position at the first UpdateSearchRegion"
    )
    rotation: Quat = Field((0.0, 0.0, 0.0, 1.0), description="region box orientation, quaternion (x, y, z, w)")
    prior_from_occupancy: Bool = Field(
        True, description="objects without an explicit prior get the occupancy-based prior"
    )
    occupancy_fill_height: Bool = Field(
        False, description="count the space below obstacles as occupied (search space under tables)"
    )
    inflation: Float = Field(0.1, ge=0, le=5.0, description="obstacle inflation radius for view positions, m")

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

    @field_validator("center")
    @classmethod
    def _center_bounded(cls, v: Vec3 | None) -> Vec3 | None:
        return _point(v, "center")

    @field_validator("rotation")
    @classmethod
    def _unit_rotation(cls, v: Quat) -> Quat:
        norm = math.sqrt(sum(x * x for x in v))
        if abs(norm - 1.0) > QUAT_TOLERANCE:
            raise ValueError(f"rotation must be a unit quaternion (x, y, z, w), got norm {norm:.6g}")
        return v

    @model_validator(mode="after")
    def _has_cells(self) -> SearchRegionConfig:
        cells = self.inflation / self.res
        if self.octree_size * cells > MAX_INFLATION_WORK:
            raise ValueError(
                f"inflation {self.inflation:g} m is {cells:g} cells of res {self.res:g} m; octree_size x "
                f"inflation / res must be <= {MAX_INFLATION_WORK} (the obstacle dilation grows with its cube)"
            )
        for axis, size in zip("xyz", self.region_size):
            if not any(_axis_cells(self.octree_size, self.res, size / 2.0)):
                raise ValueError(
                    f"the region holds no ground cell: region_size {axis} = {size:g} m is below one "
                    f"cell ({self.res:g} m) around the octree center"
                )
        return self

    def contains(self, point: Vec3) -> bool:
        """True when ``point`` (world m) lies in a ground cell of the search space (needs ``center``)."""
        S, res = self.octree_size, self.res
        x, y, z, w = (c / math.sqrt(sum(q * q for q in self.rotation)) for c in self.rotation)
        d = [p - c for p, c in zip(point, self.center)]
        # region-frame offset: R^T d, R the rotation matrix of (x, y, z, w)
        R = (
            (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
        )
        for a in range(3):
            local = sum(R[r][a] * d[r] for r in range(3))
            k = math.floor(local / res + S / 2.0)
            if not (0 <= k < S and _axis_cells(S, res, self.region_size[a] / 2.0)[k]):
                return False
        return True


class UniformPrior(_Strict):
    type: Literal["uniform"] = Field("uniform", description="prior kind: uniform over the search space")


class OccupancyPrior(_Strict):
    type: Literal["occupancy"] = Field("occupancy", description="prior kind: more mass near occupied space (thesis)")
    level: Int = Field(2, ge=0, le=7, description="octree level whose occupied nodes get extra mass (thesis: 2)")
    weight: Float = Field(
        100.0, gt=0, le=WEIGHT_MAX, description="value factor of an occupied node: weight x (2^level)^3"
    )


class PriorBox(_Strict):
    center: Vec3 = Field(description="box center, world m")
    size: Vec3 = Field(description="box edge lengths, m")
    weight: Float = Field(
        1.0, gt=0, le=WEIGHT_MAX, description="relative weight of each ground cell inside the box"
    )

    @field_validator("size")
    @classmethod
    def _size_positive(cls, v: Vec3) -> Vec3:
        return _positive_vec3(v, "size", hi=2 * COORD_MAX)

    @field_validator("center")
    @classmethod
    def _center_bounded(cls, v: Vec3) -> Vec3:
        return _point(v, "center")


class BoxesPrior(_Strict):
    type: Literal["boxes"] = Field("boxes", description="prior kind: weighted boxes")
    boxes: list[PriorBox] = Field(min_length=1, description="boxes with weights; cells outside get weight 1")


class GroundtruthPrior(_Strict):
    type: Literal["groundtruth"] = Field("groundtruth", description="prior kind: all mass at the true position (benchmarks only)")
    position: Vec3 = Field(description="true object position, world m (benchmarks only)")

    @field_validator("position")
    @classmethod
    def _position_bounded(cls, v: Vec3) -> Vec3:
        return _point(v, "position")


Prior = Annotated[
    UniformPrior | OccupancyPrior | BoxesPrior | GroundtruthPrior, Field(discriminator="type")
]


class ObjectConfig(_Strict):
    """One target object."""

    id: Annotated[str, Strict()] = Field(description="object id, also the detection label (the id rule)")
    size: Float | Vec3 = Field(0.1, description="object size: cube edge or (x, y, z), m, each in (0, 1000]")
    prior: Prior | None = Field(
        None, description="prior over the location; null = occupancy if prior_from_occupancy else uniform"
    )

    @field_validator("id")
    @classmethod
    def _id_rule(cls, v: str) -> str:
        try:
            return check_id(v, "object id")
        except ValueError as e:
            raise ValueError(str(e)) from None

    @field_validator("size")
    @classmethod
    def _size_positive(cls, v):
        return _positive_vec3((v,) * 3 if isinstance(v, float) else v, "size") and v


class DetectorConfig(_Strict):
    """Camera and detection model for one object (thesis: alpha, beta).

    Either ``alpha``/``beta`` directly, or ``true_positive``/``false_positive``
    rates, from which alpha = TP / max(FP, 1e-5) and beta = (1 - TP) / (1 - FP)
    (likelihood ratios against "object not there").
    """

    fov_deg: Float = Field(60.0, gt=0, lt=180, description="horizontal field of view, degrees")
    aspect: Float = Field(1.0, ge=0.1, le=10, description="width / height of the image")
    near: Float = Field(0.2, ge=0, le=LENGTH_MAX, description="near plane distance, m")
    far: Float = Field(2.0, gt=0, le=LENGTH_MAX, description="far plane distance, m")
    alpha: Float | None = Field(
        None, ge=0, le=LIKELIHOOD_MAX, description="Pr(label i | object in voxel, visible), unnormalized"
    )
    beta: Float | None = Field(
        None, ge=0, le=LIKELIHOOD_MAX, description="Pr(free | object in voxel, visible), unnormalized"
    )
    true_positive: Float | None = Field(None, ge=0, le=1, description="detection rate of a visible target")
    false_positive: Float | None = Field(None, ge=0, lt=1, description="rate of spurious detections")
    occlusion: Bool = Field(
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

    num_nodes: Int = Field(10, ge=1, le=200, description="view positions kept, besides the robot's own")
    sep: Float = Field(0.4, ge=0, le=LENGTH_MAX, description="minimum separation between nodes, m")
    min_degree: Int = Field(2, ge=1, le=200, description="minimum edges per node (when enough nodes exist)")
    max_degree: Int = Field(4, ge=1, le=200, description="maximum edges per node")
    num_candidates: Int = Field(400, ge=1, le=100000, description="candidate positions sampled per graph")
    score_level: Int = Field(2, ge=0, le=7, description="belief level queried to score a node")
    resample_threshold: Float = Field(
        0.4, ge=0, le=1, description="resample when the belief mass covered by the nodes falls below this"
    )
    reach_min: Vec3 | None = Field(
        None, description="reachable box min corner for the camera, world m; null = the region's octree cube"
    )
    reach_max: Vec3 | None = Field(
        None, description="reachable box max corner for the camera, world m; equal to reach_min on an axis = "
        "a rail / fixed height"
    )

    @model_validator(mode="after")
    def _check(self) -> ViewGraphConfig:
        if self.min_degree > self.max_degree:
            raise ValueError(f"min_degree ({self.min_degree}) > max_degree ({self.max_degree})")
        _point(self.reach_min, "reach_min")
        _point(self.reach_max, "reach_max")
        if (self.reach_min is None) != (self.reach_max is None):
            raise ValueError("give both reach_min and reach_max, or neither")
        if self.reach_min is not None and any(a > b for a, b in zip(self.reach_min, self.reach_max)):
            raise ValueError(
                f"reach_min {list(self.reach_min)} must not exceed reach_max {list(self.reach_max)} on any axis "
                "(equal on an axis is a rail or a fixed height)"
            )
        return self


class RewardConfig(_Strict):
    """Rewards of the 3D-MOS POMDP, in one unit: a second of robot motion costs ``cost_per_s``.

    Move reward = -(step_cost + cost_per_s x (meters / motion.linear_speed + radians /
    motion.angular_speed)); Find = r_find_correct per newly found object (r_find_wrong if
    none) - step_cost.
    """

    r_find_correct: Float = Field(100.0, gt=0, le=REWARD_MAX, description="reward per newly found object on Find")
    r_find_wrong: Float = Field(-100.0, ge=-REWARD_MAX, lt=0, description="reward of a Find that finds nothing")
    step_cost: Float = Field(1.0, ge=0, le=REWARD_MAX, description="fixed cost of any action (deciding and observing)")
    cost_per_s: Float = Field(1.0, ge=0, le=REWARD_MAX, description="Move cost per second of motion (at the motion.* speeds)")


class MotionConfig(_Strict):
    """How fast the robot moves its camera; the planner prices Moves in seconds with these.

    Set them to the robot's real (or the simulator's) speeds: translation in m/s, rotation in
    rad/s of the angle between the two camera orientations (geodesic on SO(3)). ``base`` says how
    the camera gets from one view position to another: the planner measures a Move's length
    along a collision-free path of that kind through the agent's occupancy
    (``genmos.planner.paths``) and never offers a position the base cannot reach.
    """

    linear_speed: Float = Field(1.0, gt=0, le=100, description="camera translation speed, m/s")
    angular_speed: Float = Field(0.87, gt=0, le=100, description="camera rotation speed, rad/s")
    base: Literal["free", "mobile"] = Field(
        "free", description="free: the camera moves in 3D around obstacles (arm, drone); mobile: a base drives "
        "on the floor around obstacle footprints and the camera moves vertically (Spot, MOVO)"
    )
    base_radius: Float = Field(0.0, ge=0, le=LENGTH_MAX, description="mobile: the base's radius, m")
    base_height: Float = Field(
        0.5, gt=0, le=LENGTH_MAX, description="mobile: obstacles up to this height above the floor block the base, m"
    )
    floor_z: Float | None = Field(
        None, description="mobile: world z of the floor, m; null = the search region's bottom face"
    )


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
    planning_time: Float = Field(
        0.5, gt=0, le=600, description="maximum time per PlanAction, s (the server may set a lower ceiling)"
    )
    num_sims: Int = Field(
        0, ge=0, le=10_000_000,
        description="maximum simulations per PlanAction; > 0 overrides planning_time (the server may set a lower ceiling)",
    )
    min_sims: Int = Field(128, ge=1, le=10_000_000, description="simulations always run before an early stop")
    check_sims: Int = Field(64, ge=1, le=100000, description="simulations between early-stop checkpoints")
    stop_stable: Int = Field(
        2, ge=0, le=1000, description="checkpoints in a row with the same clear best action to stop; 0 = full budget"
    )
    stop_gap: Float = Field(
        0.1, ge=0, le=100, description="value lead over the runner-up that makes an action clear, x r_find_correct"
    )
    max_depth: Int = Field(10, ge=1, le=200, description="POUCT search depth")
    discount: Float = Field(0.95, gt=0, le=1, description="discount factor")
    exploration_const: Float = Field(100.0, ge=0, le=REWARD_MAX, description="UCB1 exploration constant")
    rollout_policy: Literal["heuristic", "random", "target", "sequence"] = Field(
        "sequence", description="POUCT rollout policy (target reads the sampled target cells, heuristic does not; "
        "sequence: no rollout, the belief-greedy view-sequence value of the leaf)"
    )
    find_facing_tol_deg: Float | None = Field(
        None, gt=0, le=180, description="Find also requires the target within this angle of the view axis"
    )
    find_needs_detection: bool = Field(
        True, description="POUCT's Find is legal only right after an observation that detected a target"
    )
    move_to: Literal["all", "neighbors"] = Field(
        "neighbors", description="POUCT Move targets: the node's graph neighbours (thesis), or every graph node"
    )
    look_directions: Int = Field(3, ge=1, le=16, description="belief-chosen look directions per view position")
    one_step_tiebreak: bool = Field(
        False, description="when no root action is clear (lead < stop_gap x r_find_correct), take the Move of best "
        "one-step value among those within that gap of the best"
    )
    mr_levels: tuple[Int, ...] = Field(
        (0, 1, 2), min_length=1, max_length=8, description="octree levels of MR-POUCT's abstract problems"
    )

    @field_validator("mr_levels")
    @classmethod
    def _levels(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if any(not (0 <= x <= 7) for x in v) or len(set(v)) != len(v):
            raise ValueError(f"mr_levels must be distinct octree levels in 0..7, got {list(v)}")
        return tuple(sorted(v))


class HierarchicalConfig(_Strict):
    """Hierarchical search (``search: hierarchical``): a 2D global level over the whole region and
    one 3D local octree (``search_region.octree_size`` x ``res``) at a time (docs/architecture.md)."""

    global_res: Float = Field(0.3, ge=0.05, le=5.0, description="edge of one 2D global cell (and coarse voxel), m")
    local_size: Float | None = Field(
        None, gt=0, le=LENGTH_MAX,
        description="side of the square local region searched on a stay, m; null = octree_size x res",
    )
    num_places: Int = Field(10, ge=2, le=100, description="places of the topological graph (M), the robot's included")
    place_sep: Float = Field(1.0, ge=0, le=LENGTH_MAX, description="minimum separation between places (d_sep), m")
    min_degree: Int = Field(3, ge=1, le=100, description="minimum edges per place")
    max_degree: Int = Field(5, ge=1, le=100, description="maximum edges per place")
    resample_threshold: Float = Field(
        0.5, ge=0, le=1,
        description="resample the places when the belief their local regions cover falls below this x its value at sampling",
    )
    base_height: Float = Field(0.5, gt=0, le=LENGTH_MAX, description="height of the robot's base above floor_z, m")
    base_radius: Float = Field(0.3, ge=0, le=LENGTH_MAX, description="radius of the robot's base (places keep it free), m")
    floor_z: Float = Field(0.0, ge=-COORD_MAX, le=COORD_MAX, description="world z of the floor, m")
    camera_height: Float | None = Field(
        None, ge=-COORD_MAX, le=COORD_MAX, description="camera z at a place, m; null = the camera's height at the start"
    )
    planner: Literal["pouct", "greedy"] = Field("pouct", description="global planner (greedy: the comparison baseline)")
    num_sims: Int = Field(300, ge=1, le=1_000_000, description="global POUCT simulations per plan")
    planning_time: Float = Field(0.5, gt=0, le=600, description="global POUCT time limit per plan, CPU s of the planning thread")
    max_depth: Int = Field(8, ge=1, le=100, description="global POUCT search depth")
    exploration_const: Float = Field(100.0, ge=0, le=REWARD_MAX, description="global POUCT UCB1 exploration constant")
    stay_cost_s: Float = Field(
        5.0, ge=0, le=1.0e5, description="seconds the global model charges for a stay (lower: stays are chosen sooner)"
    )
    local_exit_fraction: Float = Field(
        0.5, ge=0, le=1,
        description="leave the local search when every unfound target's probability of being in it fell below this x its value at entry",
    )
    local_max_steps: Int = Field(15, ge=1, le=10000, description="local steps at most before control returns to the global level")
    stay_model: Literal["fixed", "learned"] = Field(
        "fixed",
        description="the global model's stay: learned = its cost and detection probability are the means over the local "
        "searches completed so far (stay_cost_s and the detector's probability count as one prior search); fixed = "
        "stay_cost_s and the detector's probability",
    )
    local_projection: Literal["fine", "coarse"] = Field(
        "fine",
        description="how a local search's observations update the 2D belief of the local region's columns: fine = the "
        "local belief's column likelihood (0.1 m occlusion, the local prior's height distribution); coarse = the coarse "
        "field of view, like every other column",
    )
    greedy_order: Literal["mass", "rate"] = Field(
        "mass",
        description="Greedy's next place: rate = the most expected finds per cost (stay's detection probability x the "
        "place's mass / (travel + stay cost)); mass = the place holding the most belief",
    )

    @model_validator(mode="after")
    def _check(self) -> HierarchicalConfig:
        if self.min_degree > self.max_degree:
            raise ValueError(f"min_degree ({self.min_degree}) > max_degree ({self.max_degree})")
        return self


MAX_GLOBAL_CELLS = 128  # global cells per side of the region (the coarse octree)


class AgentConfig(_Strict):
    """Everything CreateAgent needs for one robot."""

    search_region: SearchRegionConfig = Field(
        default_factory=SearchRegionConfig, description="the search region box and its octree"
    )
    objects: list[ObjectConfig] = Field(min_length=1, description="target objects")
    detectors: dict[str, DetectorConfig] = Field(
        default_factory=dict, description="detector per object id; missing ids use the defaults"
    )
    view_graph: ViewGraphConfig = Field(
        default_factory=ViewGraphConfig, description="view position graph sampling and the camera's reach"
    )
    reward: RewardConfig = Field(default_factory=RewardConfig, description="rewards and costs of the POMDP")
    motion: MotionConfig = Field(
        default_factory=MotionConfig, description="the camera's translation and rotation speeds (Move costs)"
    )
    planner: PlannerConfig = Field(
        default_factory=PlannerConfig, description="planner type and hyper-parameters (CreatePlanner may override)"
    )
    seed: Int = Field(0, ge=0, le=2**63 - 1, description="seed of the agent's numpy Generator")
    search: Literal["flat", "hierarchical", "auto"] = Field(
        "flat", description="flat: one octree over the region; hierarchical: 2D global + 3D local; auto: "
        "hierarchical when the region exceeds octree_size x res"
    )
    hierarchical: HierarchicalConfig = Field(
        default_factory=HierarchicalConfig, description="2D global / 3D local search (search: hierarchical)"
    )

    @property
    def is_hierarchical(self) -> bool:
        """True when this config runs hierarchical search (``search``, or ``auto`` with a region over the cube)."""
        sr = self.search_region
        return self.search == "hierarchical" or (
            self.search == "auto" and max(sr.region_size) > sr.octree_size * sr.res * (1 + 1e-9)
        )

    def local_size(self) -> float:
        """Side of the square local region, m."""
        sr = self.search_region
        h = self.hierarchical
        return float(sr.octree_size * sr.res if h.local_size is None else h.local_size)

    @model_validator(mode="after")
    def _check(self) -> AgentConfig:
        try:
            if self.is_hierarchical:
                check_hierarchical(self)
            else:
                check_cube_covers_region(self.search_region)
        except ValueError as e:
            raise ValueError(f"{_ROOT_KEY}search_region: {e}") from None
        ids = [o.id for o in self.objects]
        if len(set(ids)) != len(ids):
            raise ValueError(f"object ids must be unique, got {ids}")
        unknown = sorted(set(self.detectors) - set(ids))
        if unknown:
            raise ValueError(f"detectors name unknown object ids {shown(unknown)}")
        self.check_priors()
        if self.search_region.center is not None:
            check_reach_meets_region(self, self.search_region.center)
        return self

    def check_priors(self) -> None:
        """Groundtruth priors must lie in the search space (checked once the region center is known)."""
        region = self.search_region
        if region.center is None:
            return
        inside = _in_region_box if self.is_hierarchical else (lambda sr, p: sr.contains(p))
        for o in self.objects:
            if isinstance(o.prior, GroundtruthPrior) and not inside(region, o.prior.position):
                raise ValueError(
                    f"object {o.id}: groundtruth prior position {list(o.prior.position)} is outside the "
                    "search region"
                )

    def with_center(self, center: Vec3) -> AgentConfig:
        """This config with ``search_region.center`` set (validated again: bounds, priors)."""
        data = self.model_dump()
        data["search_region"]["center"] = tuple(float(c) for c in center)
        try:
            return AgentConfig.model_validate(data)
        except ValidationError as e:
            raise InvalidConfigError(_format_error(e)) from None

    def detector(self, object_id: str) -> DetectorConfig:
        """The detector of ``object_id`` (defaults when not configured)."""
        return self.detectors.get(object_id, DetectorConfig())




def check_cube_covers_region(sr: SearchRegionConfig) -> None:
    """ValueError unless the octree cube (``octree_size`` x ``res`` per side) covers ``region_size``."""
    cube = sr.octree_size * sr.res
    need = max(sr.region_size)
    if need <= cube * (1 + 1e-9):
        return
    res_min = need / sr.octree_size
    size_min = 1 << max(1, math.ceil(math.log2(need / sr.res - 1e-9)))
    fix = [f"raise res to >= {res_min:.4g}"]
    if size_min <= 128:
        fix.append(f"raise octree_size to {size_min}")
    fix.append(f"shrink region_size to at most {cube:.4g} m per side")
    raise ValueError(
        f"the octree cube (octree_size {sr.octree_size} x res {sr.res:g} = {cube:.4g} m per side) "
        f"is smaller than region_size {list(sr.region_size)} m; the cells outside the cube would silently be "
        f"cut from the search space. {', or '.join(fix)}"
    )


def _in_region_box(sr: SearchRegionConfig, point) -> bool:
    """True when ``point`` (world m) lies in the region box (hierarchical: the region is not one cube)."""
    d = Rotation.from_quat(sr.rotation).inv().apply(np.asarray(point, float) - np.asarray(sr.center, float))
    return bool(np.all(np.abs(d) <= np.asarray(sr.region_size, float) / 2 + 1e-9))


def check_hierarchical(config: AgentConfig) -> None:
    """ValueError unless the hierarchical keys fit the region: the local region inside the octree
    cube, the region at most MAX_GLOBAL_CELLS global cells per side, the region's height inside the cube."""
    sr, h = config.search_region, config.hierarchical
    cube = sr.octree_size * sr.res
    local = config.local_size()
    if local > cube * (1 + 1e-9):
        raise ValueError(
            f"hierarchical.local_size {local:g} m exceeds the local octree cube (octree_size {sr.octree_size} x res "
            f"{sr.res:g} = {cube:.4g} m); lower local_size or raise octree_size / res"
        )
    if sr.region_size[2] > cube * (1 + 1e-9):
        raise ValueError(
            f"region_size z = {sr.region_size[2]:g} m exceeds the local octree cube ({cube:.4g} m): a local region "
            "spans the region's whole height; raise octree_size or res"
        )
    cells = max(sr.region_size) / h.global_res + 1  # the global grid is grown by half a cell per side
    if cells > MAX_GLOBAL_CELLS + 1e-9:
        raise ValueError(
            f"region_size {list(sr.region_size)} m is {cells:.4g} cells of hierarchical.global_res {h.global_res:g} m "
            f"per side (+1); at most {MAX_GLOBAL_CELLS}: raise global_res to >= {max(sr.region_size) / (MAX_GLOBAL_CELLS - 1):.4g}"
        )
    if h.global_res < sr.res:
        raise ValueError(f"hierarchical.global_res {h.global_res:g} m must be >= search_region.res {sr.res:g} m")


def check_reach_meets_region(config: AgentConfig, center) -> None:
    """ValueError unless the view graph's reach box meets the search region box centred at ``center``.

    Exact separating-axis test between the world-aligned reach box (possibly flat) and the region
    box (rotated by ``search_region.rotation``). No reach box: nothing to check.
    """
    vg, sr = config.view_graph, config.search_region
    if vg.reach_min is None:
        return
    lo, hi = np.asarray(vg.reach_min, float), np.asarray(vg.reach_max, float)
    a_c, a_h = (lo + hi) / 2, (hi - lo) / 2
    R = Rotation.from_quat(sr.rotation).as_matrix()
    b_c, b_h = np.asarray(center, float), np.asarray(sr.region_size, float) / 2
    axes = [np.eye(3)[i] for i in range(3)] + [R[:, i] for i in range(3)]
    axes += [np.cross(np.eye(3)[i], R[:, j]) for i in range(3) for j in range(3)]
    d = b_c - a_c
    for ax in axes:
        if np.linalg.norm(ax) < 1e-9:
            continue
        ra = float(np.abs(ax) @ a_h)
        rb = float(np.abs(R.T @ ax) @ b_h)
        if abs(float(d @ ax)) > ra + rb + 1e-9:
            b_lo, b_hi = b_c - np.abs(R) @ b_h, b_c + np.abs(R) @ b_h
            raise ValueError(
                f"view_graph.reach_min / reach_max: the reach box {list(vg.reach_min)} to {list(vg.reach_max)} does not meet the search "
                f"region (center {[round(float(c), 4) for c in b_c]}, size {list(sr.region_size)}, spanning "
                f"{np.round(b_lo, 4).tolist()} to {np.round(b_hi, 4).tolist()}): no view position would be "
                "inside the region. Move reach_min / reach_max to where the camera can go inside the region, "
                "or move / grow the region (search_region.center, region_size)"
            )


_ROOT_KEY = "\x00key:"  # a top-level check's message that names its own key starts with this


def _format_error(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<root>"
        msg = e["msg"].removeprefix("Value error, ")
        if msg.startswith(_ROOT_KEY):
            parts.append(msg.removeprefix(_ROOT_KEY))
            continue
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"].endswith("_type"):  # strict types: say what was given
            msg += f" (got {shown(e.get('input'), 40)}, a {type(e.get('input')).__name__})"
        parts.append(f"{shown(key)[1:-1]}: {msg}")
        if len(parts) == 10:
            parts.append(f"... {len(err.errors()) - 10} more")
            break
    return "invalid agent config: " + "; ".join(parts)


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects a mapping key given twice (PyYAML keeps the last silently) and reads
    YAML 1.2 floats such as ``1e-3`` as numbers (YAML 1.1 makes them strings)."""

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


_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _num_nodes(data, memo: dict) -> int:
    """Nodes of ``data`` with YAML aliases expanded (shared subtrees counted once per use)."""
    if not isinstance(data, (dict, list)):
        return 1
    key = id(data)
    if key not in memo:
        memo[key] = 0  # a recursive alias counts as a leaf
        items = data.values() if isinstance(data, dict) else data
        memo[key] = 1 + len(data) + sum(_num_nodes(v, memo) for v in items)
    return memo[key]


def load_agent_config(source: str | dict, max_objects: int | None = None) -> AgentConfig:
    """Parse and validate an agent config from YAML text or a dict.

    ``max_objects``: refuse (``ResourceLimitError``) a config with more objects,
    before validating them. Raises InvalidConfigError with a message naming the bad keys
    (at most 10), including a YAML that expands to more than MAX_YAML_NODES nodes.
    """
    if isinstance(source, str):
        try:
            data = yaml.load(source, Loader=_UniqueKeyLoader)  # a SafeLoader
        except (yaml.YAMLError, RecursionError) as e:
            raise InvalidConfigError(f"agent config is not valid YAML: {one_line(str(e), 300)}") from None
    else:
        data = source
    if not isinstance(data, dict):
        raise InvalidConfigError("agent config must be a YAML mapping at the top level")
    try:
        nodes = _num_nodes(data, {})
    except RecursionError:
        nodes = MAX_YAML_NODES + 1
    if nodes > MAX_YAML_NODES:
        raise InvalidConfigError(f"agent config expands to more than {MAX_YAML_NODES} YAML nodes")
    objects = data.get("objects")
    if max_objects is not None and isinstance(objects, list) and len(objects) > max_objects:
        from genmos.errors import ResourceLimitError

        raise ResourceLimitError(f"agent config has {len(objects)} objects; the limit is {max_objects}")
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
