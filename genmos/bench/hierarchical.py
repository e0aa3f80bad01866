"""``genmos bench hierarchical``: hierarchical search on the large scenes against flat 3D search.

Per scene (``scenes/large/*.yaml`` by default) and seed, three methods on the same placements,
each over a real loopback server in this process and the real SearchLoop:

- ``hierarchical-pouct``: 2D global POUCT + 3D local POUCT (local octree ``--local-octree`` at
  ``--res``, global cells ``--global-res``);
- ``hierarchical-greedy``: the Greedy global level, the same local search;
- ``flat-3d``: one octree of 128 cells over the whole region, at the finest resolution that fits
  (region's largest side / 128, rounded up to 5 mm).

Success = every target correctly found within the scene's budget (600 s of planning + update +
simulated motion time; planning + update counted as this process's CPU seconds with ``--clock cpu``,
the default, so a loaded machine does not shorten the search). Printed JSON: one record per trial, then a summary per scene and
method: success rate, mean total time, area covered (floor m^2 in some camera frustum, columns of
0.3 m, occlusion ignored), the agent's memory (bytes of its numpy grids, the max over the trial,
read from the server's registry after every step), per-step PlanAction time (mean and max, client
side; ``update_s_max``: the longest UpdateSearchRegion + ProcessObservation step, which holds a
local region's set-up) and the process's peak RSS; the success rate comes with its 95% Wilson
interval. ``--picture PNG`` draws the first hierarchical trial. ``--from-json A,B`` summarises the
records of earlier runs (split runs in parallel processes are merged so).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
METHODS = ("hierarchical-pouct", "hierarchical-greedy", "flat-3d")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", default="multi-room,open-hall", help="scene names under scenes/large/")
    p.add_argument("--trials", type=int, default=20, help="seeds per scene and method")
    p.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + trials - 1")
    p.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated, of {METHODS}")
    p.add_argument("--res", type=float, default=0.1, help="local octree resolution, m")
    p.add_argument("--local-octree", type=int, default=64,
                   help="local octree size (cells per side; 64 at 0.1 m: a 6.4 m local region, about twice the camera's 3 m reach)")
    p.add_argument("--global-res", type=float, default=0.3, help="2D global cell, m")
    p.add_argument("--num-sims", type=int, default=200, help="POUCT simulations per plan (both levels)")
    p.add_argument("--hierarchical", dest="hier_keys", default="{}",
                   help='JSON object of further hierarchical.* keys for both hierarchical methods, e.g. {"local_projection": "coarse"}')
    p.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                   help="how planning + update time is counted in the budget (cpu: this process's CPU seconds, load-independent)")
    p.add_argument("--max-wall-s", type=float, default=None, help="start no new trial after this many wall seconds")
    p.add_argument("--picture", type=Path, default=None, help="PNG of the first hierarchical trial")
    p.add_argument("--json", dest="json_out", type=Path, default=None, help="also write the records here")
    p.add_argument("--from-json", default=None,
                   help="comma-separated record files of earlier runs (their --json file or stdout): print their summary, run nothing")


def _agent_bytes(agent) -> int:
    if hasattr(agent, "nbytes"):
        return int(agent.nbytes)
    n = sum(sum(v.nbytes for v in b.levels) for b in agent.beliefs.values())
    n += sum(a.nbytes for a in vars(agent.occupancy).values() if isinstance(a, np.ndarray))
    n += sum(len(v) for v in getattr(agent, "_vis_cache", {}).values())
    return int(n)


def _area_covered(scene, trajectory: np.ndarray, cell: float = 0.3) -> float:
    from genmos.sim import geometry as geo

    lo, hi = np.asarray(scene.region_min), np.asarray(scene.region_max)
    xs = np.arange(lo[0] + cell / 2, hi[0], cell)
    ys = np.arange(lo[1] + cell / 2, hi[1], cell)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    cols = np.stack([X.ravel(), Y.ravel()], 1)
    zs = np.linspace(lo[2] + 0.1, hi[2] - 0.1, 4)
    pts = np.concatenate([np.column_stack([cols, np.full(len(cols), z)]) for z in zs])
    seen = np.zeros(len(cols), dtype=bool)
    cam = scene.camera
    for pose in np.asarray(trajectory).reshape(-1, 7):
        ok = geo.in_frustum(pts, pose[:3], pose[3:], cam.fov_deg, cam.aspect, cam.near, cam.far)
        seen |= ok.reshape(len(zs), len(cols)).any(axis=0)
    return float(seen.sum() * cell * cell)


def _spec(method: str, scene, args):
    from genmos.sim.trial import TrialSpec

    if method == "flat-3d":
        res = math.ceil(max(scene.region_size) / 128 / 0.005) * 0.005
        return TrialSpec(planner="pouct", prior="occupancy", res=res, octree_size=128,
                         planner_params={"num_sims": args.num_sims}, max_steps=400, clock=args.clock)
    h = {**json.loads(getattr(args, "hier_keys", "{}") or "{}"), "num_sims": args.num_sims, "global_res": args.global_res,
         "planner": "greedy" if method == "hierarchical-greedy" else "pouct"}
    return TrialSpec(planner="pouct", prior="occupancy", res=args.res, octree_size=args.local_octree,
                     planner_params={"num_sims": args.num_sims}, hierarchical=h, region_step=args.global_res,
                     max_steps=400, clock=args.clock)


def _one(client, server, scene, method: str, seed: int, args, picture: Path | None) -> dict:
    from genmos.client.types import Stay
    from genmos.sim.trial import run_trial

    spec = _spec(method, scene, args)
    robot_id = f"bench-{scene.name}-{method}-{seed}"
    peak = {"bytes": 0}

    def on_step(robot, *_a, **_k):
        entry = server.registry.get(robot_id)
        if entry.agent is not None:
            peak["bytes"] = max(peak["bytes"], _agent_bytes(entry.agent))

    t0 = time.perf_counter()
    out = run_trial(client, scene, spec, seed, trial=seed, robot_id=robot_id, on_step=on_step, keep_agent=True)
    wall = time.perf_counter() - t0
    hist = out.search_result.history
    plans = [h.plan_s for h in hist]
    updates = [h.update_s for h in hist]
    stays = [h.action for h in hist if isinstance(h.action, Stay)]
    rec = dict(out.record)
    rec.update({
        "method": method, "res": spec.res, "octree_size": spec.octree_size,
        "area_covered_m2": round(_area_covered(scene, np.asarray(out.robot.trajectory)), 2),
        "agent_bytes_max": int(peak["bytes"]),
        "plan_s_mean": round(float(np.mean(plans)) if plans else 0.0, 4),
        "plan_s_max": round(float(np.max(plans)) if plans else 0.0, 4),
        "update_s_max": round(float(np.max(updates)) if updates else 0.0, 4),
        "stays": len(stays), "wall_s": round(wall, 1),
    })
    if picture is not None and method.startswith("hierarchical"):
        from genmos.sim.hier_picture import draw_hierarchical

        beliefs = {oid: (b.centers, b.edge_m, b.probs) for oid, b in client.get_object_beliefs(robot_id).items()}
        rb = client.get_robot_belief(robot_id)
        draw_hierarchical(picture, scene, out.positions, beliefs, rb.graph_nodes, rb.graph_edges,
                          [(np.asarray(s.region_center), np.asarray(s.region_size)) for s in stays],
                          np.asarray(out.robot.driven), rec["found"],
                          title=f"{scene.name}, {method}, seed {seed}: success {rec['success']}, "
                                f"{rec['total_time_s']:.0f} s")
        rec["picture"] = str(picture)
    client.delete_agent(robot_id)
    return rec


def summarize(records: list[dict]) -> list[dict]:
    """One row per (scene, method): success rate and its 95% Wilson interval, and the means / maxima
    of the module doc (``max_update_s``: the longest UpdateSearchRegion + ProcessObservation step,
    which holds a local region's set-up)."""
    from genmos.bench.suite import wilson

    out = []
    keys = sorted({(r["scene"], r["method"]) for r in records})
    for scene, method in keys:
        rs = [r for r in records if r["scene"] == scene and r["method"] == method]
        out.append({
            "scene": scene, "method": method, "trials": len(rs),
            "success_rate": round(sum(r["success"] for r in rs) / len(rs), 3),
            "success_ci95": [round(x, 3) for x in wilson(sum(r["success"] for r in rs), len(rs))],
            "targets_found_rate": round(sum(len(r["found"]) for r in rs) / sum(r["num_objects"] for r in rs), 3),
            "mean_total_time_s": round(float(np.mean([r["total_time_s"] for r in rs])), 1),
            "mean_area_covered_m2": round(float(np.mean([r["area_covered_m2"] for r in rs])), 1),
            "max_agent_mb": round(max(r["agent_bytes_max"] for r in rs) / 2**20, 1),
            "mean_plan_s": round(float(np.mean([r["plan_s_mean"] for r in rs])), 3),
            "max_plan_s": round(max(r["plan_s_max"] for r in rs), 3),
            "max_update_s": (round(max(r["update_s_max"] for r in rs), 3)
                             if all("update_s_max" in r for r in rs) else None),
            "mean_stays": round(float(np.mean([r["stays"] for r in rs])), 1),
        })
    return out


def _from_json(spec: str) -> int:
    records = []
    for name in (x.strip() for x in spec.split(",") if x.strip()):
        path = Path(name)
        if not path.is_file():
            print(f"--from-json: no file {path}", file=sys.stderr)
            return 2
        for line in path.read_text().splitlines():  # a run's --json file or its stdout (other lines skipped)
            try:
                rec = json.loads(line) if line.startswith("{") else {}
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict) and "method" in rec and "scene" in rec:
                records.append(rec)
    if not records:
        print(f"--from-json: no trial records in {spec}", file=sys.stderr)
        return 2
    print(json.dumps({"summary": summarize(records), "seeds": sorted({r["seed"] for r in records})}, indent=1))
    return 0


def run(args) -> int:
    if args.from_json is not None:
        return _from_json(args.from_json)
    from genmos.client import GenMOSClient
    from genmos.server import ServerSettings, create_server
    from genmos.sim.scene import load_scene

    try:
        extra = json.loads(args.hier_keys)
    except json.JSONDecodeError as e:
        extra = e
    if not isinstance(extra, dict):
        print(f"--hierarchical: a JSON object of hierarchical.* keys, got {args.hier_keys!r}", file=sys.stderr)
        return 2
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = sorted(set(methods) - set(METHODS))
    if bad:
        print(f"--methods: unknown {bad}; known {list(METHODS)}", file=sys.stderr)
        return 2
    scenes = [load_scene(REPO / "scenes" / "large" / f"{n.strip()}.yaml") for n in args.scenes.split(",") if n.strip()]
    server, port = create_server(ServerSettings(host="127.0.0.1", port=0))
    client = GenMOSClient(f"127.0.0.1:{port}", plan_timeout=600.0)
    records: list[dict] = []
    t_start = time.perf_counter()
    picture = args.picture
    try:
        for seed in range(args.first_seed, args.first_seed + args.trials):
            for scene in scenes:
                for method in methods:
                    if args.max_wall_s is not None and time.perf_counter() - t_start > args.max_wall_s:
                        raise StopIteration
                    rec = _one(client, server, scene, method, seed, args, picture)
                    if "picture" in rec:
                        picture = None
                    records.append(rec)
                    print(json.dumps(rec), flush=True)
    except StopIteration:
        print(f"stopped after {args.max_wall_s} wall s (--max-wall-s)", file=sys.stderr)
    finally:
        client.close()
        server.stop(0.5)
    summary = {"summary": summarize(records) if records else [], "seeds": sorted({r["seed"] for r in records}),
               "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
               "command": "genmos bench hierarchical " + " ".join(sys.argv[3:])}
    print(json.dumps(summary, indent=1))
    if args.json_out is not None:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text("\n".join(json.dumps(r) for r in records) + "\n" + json.dumps(summary) + "\n")
    return 0
