"""``genmos bench planner``: POUCT simulations per second, plan time and view-graph time.

Per scene and prior: ``sims_per_s`` at planning_time = 1 s (``--planning-time``) without early
stop, ``plan_ms`` at num_sims = 200 (``--num-sims``) without early stop, ``plan_adaptive_ms`` and
``adaptive_sims`` (the default early stop, at most 10 x num_sims = 2,000 simulations),
``mr_plan_ms`` (MR-POUCT, levels 0-2, num_sims simulations in all), ``views_ms``
(choosing every node's look directions), ``graph_ms`` (sample a view graph),
``vis_ms`` (the per-node visibility cache of one graph: six octree-camera ray
casts per node), ``max_depth_reached`` (deepest tree node after the 1 s plan). Scenes: the
two-tables cloud built here (3.2 x 3.2 x 2.4 m at 0.1 m, octree 32, two
targets, 10 nodes) with uniform and occupancy priors, and the lab121 lidar map
from ``../shared/data/lab121`` when present (``--scenes`` picks; times are medians, or the best
for graph_ms, over ``--repeats``).

``--clock wall`` (default) times with the wall clock: on an idle machine that is what a robot waits.
``--clock cpu`` counts the CPU seconds of this process instead (``time.process_time``; the planner is
single-threaded), so a shared, loaded machine does not inflate the figures; ``sims_per_s`` is then
the simulations of the 1 s plan over its CPU seconds. Each result names its ``clock``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

# (min, max) boxes of the two-tables scene, world m; region centred at (0, 0, 1.2)
TWO_TABLES_BOXES = [
    ((-1.6, -1.6, 0.0), (1.6, 1.6, 0.05)),  # floor
    ((-1.2, -1.2, 0.65), (-0.4, -0.3, 0.75)),  # table 1 top
    ((-1.2, -1.2, 0.0), (-1.1, -1.1, 0.65)),  # table 1 leg
    ((-0.5, -0.4, 0.0), (-0.4, -0.3, 0.65)),  # table 1 leg
    ((0.4, 0.3, 0.65), (1.2, 1.2, 0.75)),  # table 2 top
    ((1.1, 1.1, 0.0), (1.2, 1.2, 0.65)),  # table 2 leg
    ((0.4, 0.3, 0.0), (0.5, 0.4, 0.65)),  # table 2 leg
    ((-0.05, -1.6, 0.0), (0.05, 0.2, 1.4)),  # separating board
    ((-1.6, 0.6, 0.0), (-1.3, 1.5, 1.8)),  # shelf frame
]


def box_cloud(boxes, spacing: float = 0.05) -> np.ndarray:
    """float32 (N, 3) points filling axis-aligned (min, max) boxes on a ``spacing`` lattice."""
    pts = []
    for lo, hi in boxes:
        axes = [np.arange(a, b + 1e-9, spacing) if b - a > spacing else np.array([(a + b) / 2]) for a, b in zip(lo, hi)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        pts.append(g)
    return np.concatenate(pts).astype(np.float32)


def two_tables_config(prior: str, planner: dict | None = None) -> dict:
    objects = [{"id": "cup", "size": 0.12}, {"id": "book", "size": [0.14, 0.08, 0.1]}]
    if prior == "uniform":
        for o in objects:
            o["prior"] = {"type": "uniform"}
    return {
        "search_region": {"octree_size": 32, "res": 0.1, "region_size": [3.2, 3.2, 2.4], "center": [0.0, 0.0, 1.2]},
        "objects": objects,
        "view_graph": {"num_nodes": 10, "sep": 0.4},
        "planner": planner or {},
        "seed": 1,
    }


def _lab121_config() -> tuple[dict, np.ndarray, np.ndarray] | str:
    import yaml

    from genmos.sim.scene import shared_data_dir

    lab = shared_data_dir() / "lab121"  # $GENMOS_DATA/lab121, default ../shared/data beside the repo
    scene_path = lab / "scene.yaml"
    if not scene_path.exists():
        return f"lab121 data not found at {lab.resolve()} (set GENMOS_DATA to the shared data directory)"
    scene = yaml.safe_load(scene_path.read_text())
    cloud = np.load(lab / scene.get("environment_cloud", "points.npy")).astype(np.float32)
    reg = scene["region"]
    cfg = {
        "search_region": {"octree_size": 32, "res": 0.1, "region_size": list(reg["size"]), "center": list(reg["center"])},
        "objects": [{"id": o["id"], "size": o["size"]} for o in scene["objects"]],
        "view_graph": {"num_nodes": 10, "sep": 0.4},
        "seed": 1,
    }
    start = scene["robot"]["start"]
    yaw = np.radians(start.get("yaw_deg", 0.0))
    pose = np.array([*start["position"], 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    return cfg, cloud, pose


def measure(cfg_dict: dict, cloud: np.ndarray, pose7: np.ndarray, repeats: int = 5, planning_time: float = 1.0,
            num_sims: int = 200, clock: str = "wall") -> dict:
    """Timings of one scene/prior (see the module doc); ``clock``: ``wall`` or ``cpu``."""
    if clock not in ("wall", "cpu"):
        raise ValueError(f"clock must be 'wall' or 'cpu', got {clock!r}")
    now = time.process_time if clock == "cpu" else time.perf_counter
    from genmos.config import PlannerConfig, load_agent_config
    from genmos.planner.agent import SearchAgent
    from genmos.planner.view_graph import node_visibility, sample_view_graph

    agent = SearchAgent(load_agent_config(cfg_dict), cloud, pose7)
    # view graph sampling alone (visibility excluded), best of repeats after one warm-up
    beliefs = agent.planning_beliefs(unfound_only=True)
    graph_t = []
    for _ in range(repeats + 1):
        t = now()
        g = sample_view_graph(agent.region, agent.occupancy, beliefs, pose7[:3], agent.config.view_graph,
                              agent._reach_m(), np.random.default_rng(0))
        graph_t.append(now() - t)
    t = now()
    for p in g.positions_world:
        node_visibility(agent.region, agent.occupancy, p, agent._reach_m())
    vis_s = now() - t
    agent.set_planner(PlannerConfig(type="pouct", planning_time=planning_time, stop_stable=0))
    agent.prepare_planning()
    agent.set_look_views(range(agent.problem.num_nodes))
    agent.planner.plan(agent)  # warm-up (view and observation caches)
    t = now()
    agent.planner.plan(agent)
    spent = now() - t
    st = agent.planner.last_stats
    sims_per_s = st["num_sims"] / (spent if clock == "cpu" else st["planning_time_s"])
    depth = st["max_depth"]
    views_t = []
    for _ in range(repeats):
        t = now()
        agent.set_look_views(range(agent.problem.num_nodes))
        views_t.append(now() - t)

    def plan_times(cfg: PlannerConfig) -> tuple[float, float]:
        agent.set_planner(cfg)
        ts, sims = [], []
        for _ in range(repeats):
            t = now()
            planned = agent.plan()
            ts.append(now() - t)
            sims.append(planned.stats["num_sims"])
        return 1000 * float(np.median(ts)), float(np.median(sims))

    plan_ms, _ = plan_times(PlannerConfig(type="pouct", num_sims=num_sims, stop_stable=0))
    adaptive_ms, adaptive_sims = plan_times(PlannerConfig(type="pouct", num_sims=10 * num_sims))
    mr_ms, _ = plan_times(PlannerConfig(type="mr-pouct", num_sims=num_sims, stop_stable=0))
    return {
        "sims_per_s": round(sims_per_s, 1),
        "plan_ms": round(plan_ms, 2),
        "plan_adaptive_ms": round(adaptive_ms, 2),
        "adaptive_sims": int(adaptive_sims),
        "mr_plan_ms": round(mr_ms, 2),
        "views_ms": round(1000 * float(np.median(views_t)), 2),
        "graph_ms": round(1000 * float(min(graph_t[1:])), 2),
        "vis_ms": round(1000 * vis_s, 2),
        "max_depth_reached": int(depth),
        "num_nodes": int(g.num_nodes),
        "clock": clock,
    }


def two_tables_start() -> np.ndarray:
    return np.array([0.8, -0.8, 1.2, 0.0, 0.0, np.sin(3 * np.pi / 8), np.cos(3 * np.pi / 8)])


def run_all(scenes=("two-tables", "lab121"), **kw) -> dict:
    """Timings per scene and prior (``kw``: :func:`measure`'s repeats, planning_time, num_sims)."""
    out: dict = {}
    if "two-tables" in scenes:
        cloud = box_cloud(TWO_TABLES_BOXES)
        out["two-tables"] = {prior: measure(two_tables_config(prior), cloud, two_tables_start(), **kw)
                             for prior in ("occupancy", "uniform")}
    if "lab121" not in scenes:
        return out
    lab = _lab121_config()
    if isinstance(lab, str):
        out["lab121"] = {"skipped": lab}
    else:
        cfg, cloud, pose = lab
        out["lab121"] = {"occupancy": measure(cfg, cloud, pose, **kw)}
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object (default: indented JSON)")
    parser.add_argument("--scenes", nargs="+", choices=("two-tables", "lab121"), default=["two-tables", "lab121"],
                        help="scenes to measure")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per timing (>= 1)")
    parser.add_argument("--planning-time", type=float, default=1.0, help="s of the sims_per_s plan")
    parser.add_argument("--num-sims", type=int, default=200, help="simulations of plan_ms and mr_plan_ms")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="time with the wall clock (default) or this process's CPU seconds (a loaded machine "
                        "does not inflate them)")


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1 or args.num_sims < 1 or not args.planning_time > 0:
        raise SystemExit("genmos bench planner: --repeats and --num-sims must be >= 1, --planning-time > 0")
    res = run_all(args.scenes, repeats=args.repeats, planning_time=args.planning_time, num_sims=args.num_sims,
                  clock=args.clock)
    print(json.dumps(res) if args.json else json.dumps(res, indent=2))
    return 0
