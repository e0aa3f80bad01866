"""Derive the agent config (the YAML CreateAgent takes) from a scene.

Region = the scene's region box; ``octree_size`` = the smallest power of two
with ``octree_size * res`` covering the region's largest side; camera and
detector from the scene; the view graph's reachable box from ``robot.reach``;
the prior per object from ``prior``: ``uniform``, ``occupancy`` (the thesis'
occupancy-based prior), or ``groundtruth`` (the trial's true positions); the
scene's ``robot.speed`` as the agent's ``motion`` speeds and its ``robot.base``
(a mobile base's radius, height and floor) as the agent's ``motion.base``.

The detector rates the agent is given are :func:`agent_rates`: a ``genmos sim
--agent-true-positive / --agent-false-positive`` flag, else the scene's
``agent_detector``, else the simulator's true rates (``detector``) - so a
scene or a flag can make the agent's model miscalibrated.
"""

from __future__ import annotations

import math

import numpy as np
import yaml

from genmos.config import AgentConfig, load_agent_config
from genmos.sim.scene import Scene, SceneError

PRIORS = ("uniform", "occupancy", "groundtruth")


def planner_types() -> list[str]:
    """Planner type names the agent config accepts (``PlannerConfig.type``, the same names as the
    planner registry ``genmos.planner.PLANNERS``; read from genmos.config: genmos.sim does not
    import genmos.planner)."""
    import typing

    from genmos.config import PlannerConfig

    return list(typing.get_args(PlannerConfig.model_fields["type"].annotation))


def agent_rates(scene: Scene, true_positive: float | None = None,
                false_positive: float | None = None) -> tuple[float, float]:
    """(true_positive, false_positive) of the agent's detector model: the arguments when given, else the
    scene's ``agent_detector`` entries, else the simulator's true rates."""
    tp = true_positive if true_positive is not None else scene.agent_detector.true_positive
    fp = false_positive if false_positive is not None else scene.agent_detector.false_positive
    return (scene.detector.true_positive if tp is None else float(tp),
            scene.detector.false_positive if fp is None else float(fp))


def octree_size_for(region_size, res: float) -> int:
    """Smallest power of two n (>= 2) with n * res >= every side of the region."""
    need = max(region_size) / res
    n = 2 ** max(1, math.ceil(math.log2(need - 1e-9)))
    if n > 128:
        raise SceneError(f"region {list(region_size)} at res {res} m needs octree_size {n} > 128; use a coarser res")
    return int(n)


def agent_config_dict(scene: Scene, positions: dict[str, np.ndarray] | None, prior: str = "occupancy",
                      res: float = 0.1, octree_size: int | None = None, planner: dict | None = None,
                      seed: int = 0, agent_true_positive: float | None = None,
                      agent_false_positive: float | None = None) -> dict:
    """The agent config of ``scene`` as a plain dict (validated by :func:`genmos.config.load_agent_config`);
    detector rates per :func:`agent_rates`."""
    if prior not in PRIORS:
        raise ValueError(f"prior must be one of {PRIORS}, got {prior!r}")
    if prior == "groundtruth" and positions is None:
        raise ValueError("the groundtruth prior needs the trial's true positions")
    size = octree_size or octree_size_for(scene.region_size, res)
    cam = scene.camera
    det = scene.detector
    tp, fp = agent_rates(scene, agent_true_positive, agent_false_positive)
    objects = []
    for ob in scene.objects:
        entry: dict = {"id": ob.id, "size": [float(s) for s in ob.size]}
        if prior == "groundtruth":
            entry["prior"] = {"type": "groundtruth", "position": [float(x) for x in positions[ob.id]]}
        else:
            entry["prior"] = {"type": prior}
        objects.append(entry)
    cfg = {
        "search_region": {
            "octree_size": size,
            "res": float(res),
            "region_size": [float(s) for s in scene.region_size],
            "center": [float(c) for c in scene.region_center],
            "prior_from_occupancy": prior == "occupancy",
        },
        "objects": objects,
        "detectors": {
            ob.id: {
                "fov_deg": cam.fov_deg, "aspect": cam.aspect, "near": cam.near, "far": cam.far,
                "true_positive": tp, "false_positive": fp,
                "occlusion": det.occlusion,
            }
            for ob in scene.objects
        },
        "view_graph": {
            "reach_min": [float(x) for x in scene.reach_min],
            "reach_max": [float(x) for x in scene.reach_max],
        },
        "motion": {"linear_speed": float(scene.linear_speed), "angular_speed": float(scene.angular_speed)},
        "seed": int(seed),
    }
    if "motion" in AgentConfig.model_fields:  # the planner prices Moves at the robot's speeds, along its paths
        cfg["motion"] = {"linear_speed": float(scene.linear_speed), "angular_speed": float(scene.angular_speed)}
        if scene.base.type == "mobile":
            cfg["motion"].update(base="mobile", base_radius=float(scene.base.radius),
                                 base_height=float(scene.base.height - scene.base.floor),
                                 floor_z=float(scene.base.floor))
    if planner:
        cfg["planner"] = dict(planner)
    return cfg


def agent_config_yaml(scene: Scene, positions: dict[str, np.ndarray] | None, **kwargs) -> str:
    """YAML text of :func:`agent_config_dict`, validated against the schema first."""
    cfg = agent_config_dict(scene, positions, **kwargs)
    load_agent_config(cfg)  # raises InvalidConfigError naming the key
    return yaml.safe_dump(cfg, sort_keys=False)


def validated(cfg: dict) -> AgentConfig:
    """The schema object of a derived config (for callers that want the typed view)."""
    return load_agent_config(cfg)
