"""``genmos bench fairness --json``: how long one robot waits while others load the server.

Against an in-process server with the default settings (16 workers): ``--streams``
ListenServer streams (spread over robots, at most ``max_streams_per_robot`` each)
and ``--plans`` PlanActions of ``--planning-time`` s each run while a separate
robot repeats GetRobotBelief and a health Check. Reports their latencies
(median and max, ms) under that load and idle, and how many plans the server
refused (RESOURCE_EXHAUSTED beyond ``max_plan_queue``; up to ``max_plans`` plan at
once, the others wait for a slot).
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time

import numpy as np

YAML = """
search_region: {octree_size: 16, res: 0.2, region_size: [3.2, 3.2, 1.6], center: [0.0, 0.0, 0.8]}
objects: [{id: cup}]
view_graph: {num_nodes: 6, num_candidates: 100}
planner: {type: pouct, planning_time: PLAN_S, max_depth: 6}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object (the default output)")
    parser.add_argument("--streams", type=int, default=8, help="open ListenServer streams during the load")
    parser.add_argument("--plans", type=int, default=10, help="concurrent PlanActions asked for")
    parser.add_argument("--planning-time", type=float, default=8.0, help="seconds per PlanAction")
    parser.add_argument("--probes", type=int, default=20, help="GetRobotBelief / health probes per phase")
    parser.add_argument("--max-plans", type=int, default=2, help="the server's max_plans")


def _cloud() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.uniform([-1.6, -1.6, 0.0], [1.6, 1.6, 0.05], size=(3000, 3)).astype(np.float32)


def _probe(client, health, n: int) -> dict:
    from grpc_health.v1 import health_pb2

    belief, check = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        client.get_robot_belief("victim")
        belief.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        health.Check(health_pb2.HealthCheckRequest(service=""), timeout=30)
        check.append((time.perf_counter() - t0) * 1e3)
        time.sleep(0.05)
    return {
        "get_robot_belief_ms": {"median": round(statistics.median(belief), 1), "max": round(max(belief), 1)},
        "health_ms": {"median": round(statistics.median(check), 1), "max": round(max(check), 1)},
    }


def run(args: argparse.Namespace) -> int:
    from grpc_health.v1 import health_pb2_grpc

    from genmos.client.client import GenMOSClient
    from genmos.client.errors import GenMOSClientError
    from genmos.client.types import Pose
    from genmos.server.app import ServerSettings, create_server
    from genmos.server.limits import ServerLimits

    server, port = create_server(ServerSettings(port=0, limits=ServerLimits(max_plans=args.max_plans)))
    start = Pose((-1.2, -1.2, 1.0))
    yaml_text = YAML.replace("PLAN_S", str(args.planning_time))
    per_robot = server.registry.limits.max_streams_per_robot
    planners = [f"plan-{i}" for i in range(args.plans)]
    listeners = [f"listen-{i}" for i in range(-(-args.streams // per_robot))]
    outcome: list[str] = []
    try:
        with GenMOSClient(f"127.0.0.1:{port}", timeout=120, plan_timeout=600) as c:
            health = health_pb2_grpc.HealthStub(c.channel)
            for rid in ["victim", *planners, *listeners]:
                c.create_agent(rid, yaml_text)
                c.update_search_region(rid, _cloud(), start)
                c.create_planner(rid)
            idle = _probe(c, health, args.probes)
            streams = []
            for k in range(args.streams):
                s = c.listen_server(listeners[k // per_robot])
                next(iter(s))
                streams.append(s)

            def plan(rid):
                try:
                    c.plan_action(rid)
                    outcome.append("planned")
                except GenMOSClientError as e:
                    outcome.append(e.code.name)

            threads = [threading.Thread(target=plan, args=(rid,)) for rid in planners]
            for t in threads:
                t.start()
            deadline = time.monotonic() + 10
            while server.gate.admitted_plans < min(args.plans, server.registry.limits.max_plan_queue):
                if time.monotonic() > deadline:
                    break
                time.sleep(0.01)
            running = server.gate.running_plans
            loaded = _probe(c, health, args.probes)
            still = server.gate.running_plans
            for t in threads:
                t.join()
            for s in streams:
                s.cancel()
    finally:
        server.stop(0)
    out = {
        "idle": idle,
        "loaded": loaded,
        "streams": args.streams,
        "plans_asked": args.plans,
        "plans_running_during_probes": [running, still],  # at the first and after the last probe
        "plans_refused": outcome.count("RESOURCE_EXHAUSTED"),
        "planning_time_s": args.planning_time,
        "max_workers": 16,
        "max_plans": server.registry.limits.max_plans,
        "max_plan_queue": server.registry.limits.max_plan_queue,
    }
    print(json.dumps(out, indent=None if args.json else 2))
    return 0
