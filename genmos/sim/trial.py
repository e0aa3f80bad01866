"""One simulated search trial over gRPC, its result record, and summaries of many.

A trial: place the objects from the trial seed, build the :class:`SimRobot`,
derive (or take) the agent config, and run :class:`genmos.client.loop.SearchLoop`
with the scene's budget on a clock that counts planning + belief update +
simulated motion time (the thesis' "total system time" without visualization).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import yaml

from genmos.config import load_agent_config
from genmos.errors import InvalidConfigError
from genmos.sim.agent_config import agent_config_yaml
from genmos.sim.robot import SimRobot, SimWorld
from genmos.sim.scene import Scene, place_objects

RESULT_KEYS = ("scene", "planner", "prior", "seed", "success", "found", "num_objects", "false_finds", "steps",
               "path_length_m", "planning_time_s", "total_time_s", "motion_time_s", "failed_moves",
               "false_find_reasons", "agent_true_positive", "agent_false_positive", "reason", "clock")


@dataclass
class TrialSpec:
    """What to run: planner ``pouct | greedy | random`` (+ PlannerConfig overrides), prior, resolution."""

    planner: str = "pouct"
    prior: str | None = "occupancy"  # None only with ``config_yaml``: keep that config's priors
    res: float = 0.1
    octree_size: int | None = None
    planner_params: dict = field(default_factory=dict)
    config_yaml: str | None = None  # an explicit agent config (else derived from the scene)
    max_steps: int = 200
    depth_cloud: bool = False  # send the depth camera's points with every observation
    agent_true_positive: float | None = None  # the agent's detector model (None: scene's agent_detector / true)
    agent_false_positive: float | None = None
    place: str | None = None  # "surface" | "free": replaces every object's placement (None: the scene's)
    clock: str = "wall"  # "wall" | "cpu": how planning and update time are counted (see run_trial)


@dataclass
class TrialOutcome:
    """The result record (``RESULT_KEYS``) plus what a picture or log needs."""

    record: dict
    robot: SimRobot
    search_result: object
    config_yaml: str
    positions: dict[str, np.ndarray]


def with_placement(scene: Scene, place: str | None) -> Scene:
    """``scene`` with every object placed by ``place`` (``surface`` | ``free``); unchanged for None."""
    if place is None:
        return scene
    if place not in ("surface", "free"):
        raise InvalidConfigError(f"place must be 'surface' or 'free', got {place!r}")
    objs = tuple(dataclasses.replace(o, position=None, positions=None, place=place) for o in scene.objects)
    return dataclasses.replace(scene, objects=objs)


def _config_for(scene: Scene, positions: dict[str, np.ndarray], spec: TrialSpec, seed: int) -> str:
    planner = {"type": spec.planner, **spec.planner_params}
    if spec.config_yaml is None:
        return agent_config_yaml(scene, positions, prior=spec.prior, res=spec.res, octree_size=spec.octree_size,
                                 planner=planner, seed=seed, agent_true_positive=spec.agent_true_positive,
                                 agent_false_positive=spec.agent_false_positive)
    try:
        cfg = yaml.safe_load(spec.config_yaml)
    except yaml.YAMLError as e:
        raise InvalidConfigError(f"agent config: not valid YAML: {e}") from None
    if not isinstance(cfg, dict):
        raise InvalidConfigError(f"agent config: must be a mapping, got {type(cfg).__name__}")
    cfg["seed"] = int(seed)
    cfg["planner"] = {**(cfg.get("planner") or {}), **planner}
    if spec.prior == "groundtruth":
        for ob in cfg.get("objects", []):
            if ob.get("id") in positions:
                ob["prior"] = {"type": "groundtruth", "position": [float(x) for x in positions[ob["id"]]]}
    elif spec.prior is not None:  # uniform | occupancy: replaces the file's priors, so the record is true
        for ob in cfg.get("objects", []):
            ob["prior"] = {"type": spec.prior}
        if isinstance(cfg.get("search_region"), dict):
            cfg["search_region"]["prior_from_occupancy"] = spec.prior == "occupancy"
    rates = {k: v for k, v in (("true_positive", spec.agent_true_positive),
                                ("false_positive", spec.agent_false_positive)) if v is not None}
    if rates:  # a miscalibration flag replaces the file's rates for every object
        dets = cfg.setdefault("detectors", {}) or {}
        cfg["detectors"] = dets
        for ob in cfg.get("objects", []):
            dets[ob["id"]] = {**(dets.get(ob["id"]) or {}), **rates}
    load_agent_config(cfg)  # raises InvalidConfigError naming the key, before any trial starts
    return yaml.safe_dump(cfg, sort_keys=False)


def _agent_rates(config_yaml: str) -> tuple[float | None, float | None]:
    """The agent's detector (true, false) positive rates when every object has the same ones, else None."""
    cfg = load_agent_config(yaml.safe_load(config_yaml))
    tps = {cfg.detector(o.id).true_positive for o in cfg.objects}
    fps = {cfg.detector(o.id).false_positive for o in cfg.objects}
    return (tps.pop() if len(tps) == 1 else None, fps.pop() if len(fps) == 1 else None)


def config_prior(config_yaml: str) -> str:
    """The prior an agent config gives its objects: their common type (a null prior is occupancy
    when ``search_region.prior_from_occupancy``, else uniform), or ``mixed``."""
    cfg = yaml.safe_load(config_yaml)
    from_occ = (cfg.get("search_region") or {}).get("prior_from_occupancy", True)
    kinds = {(ob.get("prior") or {}).get("type") or ("occupancy" if from_occ else "uniform")
             for ob in cfg.get("objects") or []}
    return kinds.pop() if len(kinds) == 1 else "mixed"


def run_trial(client, scene: Scene, spec: TrialSpec, seed: int, trial: int = 0, robot_id: str | None = None,
              on_step: Callable | None = None, keep_agent: bool = False) -> TrialOutcome:
    """Run one trial against ``client`` (a connected ``GenMOSClient``) and return its outcome.

    ``on_step(robot, *loop_args)`` is called after every step with the SimRobot first.

    Object placement and the robot's detector noise are seeded from ``seed``; trial ``trial``
    uses entry ``trial mod len`` of ``positions`` lists. The loop stops when every target is
    found, after ``spec.max_steps`` steps, or when planning + update + motion time exceeds
    ``scene.budget_s``. ``success`` = every target correctly found within the budget. A move the
    robot declines (unreachable goal) is reported aborted and the loop plans again (the budget and
    ``max_steps`` still bound the trial).

    ``spec.clock``: ``wall`` counts planning and update as the wall time of the RPCs; ``cpu``
    counts the CPU seconds this process spent during them (``time.process_time``: client, gRPC
    and, with a server started in this process, the server's work), so a loaded machine does
    not lengthen the trial. ``cpu`` needs the server in this process (see :func:`connect`).
    """
    import time

    from genmos.client.loop import SearchLoop

    if spec.clock not in ("wall", "cpu"):
        raise InvalidConfigError(f"clock must be 'wall' or 'cpu', got {spec.clock!r}")
    scene = with_placement(scene, spec.place)
    positions = place_objects(scene, seed, trial)
    world = SimWorld(scene, positions, res=spec.res)
    robot = SimRobot(world, np.random.default_rng([seed, 1]), depth_cloud=spec.depth_cloud)
    config_yaml = _config_for(scene, positions, spec, seed)
    robot_id = robot_id or f"sim-{scene.name}-{seed}"
    step_cb = (lambda *a, **kw: on_step(robot, *a, **kw)) if on_step is not None else None
    loop_kwargs = {"max_steps": spec.max_steps, "time_budget_s": scene.budget_s, "on_step": step_cb,
                   "retry_failed_moves": spec.max_steps}
    if keep_agent:
        loop_kwargs["keep_agent"] = True
    loop = SearchLoop(client, robot, robot_id, config_yaml, planner={"type": spec.planner, **spec.planner_params},
                      clock=lambda: loop.planning_time_s + loop.update_time_s + robot.motion_time_s,
                      timer=time.process_time if spec.clock == "cpu" else time.perf_counter, **loop_kwargs)
    result = loop.run()
    found = [i for i in scene.object_ids if i in set(result.found)]
    total = float(result.planning_time_s + result.update_time_s + robot.motion_time_s)
    rates = _agent_rates(config_yaml)
    record = {
        "scene": scene.name,
        "planner": spec.planner,
        "prior": spec.prior if spec.prior is not None else config_prior(config_yaml),
        "seed": int(seed),
        "success": bool(len(found) == len(scene.object_ids) and total <= scene.budget_s),
        "found": found,
        "num_objects": len(scene.object_ids),
        "false_finds": int(result.false_finds),
        "steps": int(result.steps),
        "path_length_m": round(float(robot.path_length_m), 4),
        "planning_time_s": round(float(result.planning_time_s), 4),
        "total_time_s": round(total, 4),
        "motion_time_s": round(float(robot.motion_time_s), 4),
        "failed_moves": int(robot.failed_moves),
        "false_find_reasons": dict(robot.false_find_reasons),
        "agent_true_positive": rates[0],
        "agent_false_positive": rates[1],
        "reason": result.reason,
        "clock": spec.clock,
    }
    return TrialOutcome(record, robot, result, config_yaml, positions)


@contextlib.contextmanager
def connect(address: str | None) -> Iterator[tuple[object, str]]:
    """A ``GenMOSClient`` to ``address``, or to a server started in this process on a free loopback port."""
    from genmos.client import GenMOSClient

    server = None
    if address is None:
        from genmos.server import ServerSettings, create_server

        server, port = create_server(ServerSettings(host="127.0.0.1", port=0))
        address = f"127.0.0.1:{port}"
    client = GenMOSClient(address)
    try:
        yield client, address
    finally:
        with contextlib.suppress(Exception):
            client.close()
        if server is not None:
            server.stop(0.5)


# --------------------------------------------------------------------------- summaries
def _mean_std(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs, dtype=np.float64)
    if len(a) == 0:
        return math.nan, math.nan
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0


def summarize(records: list[dict]) -> dict:
    """Aggregate trial records: n, success rate (with a 95% Wilson interval), mean and std of the metrics."""
    n = len(records)
    k = sum(r["success"] for r in records)
    out = {"n": n, "success_rate": k / n if n else math.nan}
    if n:
        z = 1.96
        p = k / n
        den = 1 + z * z / n
        mid = (p + z * z / (2 * n)) / den
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
        out["success_ci95"] = (max(0.0, mid - half), min(1.0, mid + half))
    for key in ("path_length_m", "planning_time_s", "total_time_s", "steps", "false_finds"):
        out[key] = _mean_std([r[key] for r in records])
    return out


def format_table(groups: list[tuple[str, list[dict]]]) -> str:
    """A plain-text table, one row per (label, records)."""
    head = f"{'setting':<34} {'n':>3} {'length m':>13} {'planning s':>13} {'total s':>15} {'success':>8}"
    lines = [head, "-" * len(head)]
    for label, recs in groups:
        s = summarize(recs)
        if not s["n"]:
            continue
        lines.append(
            f"{label:<34} {s['n']:>3} {s['path_length_m'][0]:>6.2f} ± {s['path_length_m'][1]:<4.2f}"
            f" {s['planning_time_s'][0]:>6.2f} ± {s['planning_time_s'][1]:<4.2f}"
            f" {s['total_time_s'][0]:>7.2f} ± {s['total_time_s'][1]:<5.2f} {100 * s['success_rate']:>7.0f}%"
        )
    return "\n".join(lines)
