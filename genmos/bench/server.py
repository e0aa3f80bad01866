"""``genmos bench server --json``: RPC latencies over loopback (medians over repeats).

Measures, against an in-process server on 127.0.0.1 (or ``--address``):
``update_region_ms`` (UpdateSearchRegion with a 100,000-point cloud into an
existing 32^3 agent), ``first_region_ms`` (the first UpdateSearchRegion, which
builds the agent), ``process_observation_ms`` (one 3D box detection, 32^3),
``plan_action_ms`` (POUCT, num_sims 200) and ``get_beliefs_ms`` (top 1,000
voxels of one object). Targets: update_region_ms <= 150, process_observation_ms <= 20.
In-process it also times the same two calls on the core agent directly
(``core_*_ms``), so the wire's share is the difference.

``recording`` (``--no-recording`` skips it): two ``genmos serve`` processes on
loopback, a plain one and one with ``--record``, each given the same agent and
the same calls, then PlanAction timed alternately on the two (each plan
followed by a ProcessObservation with a detection, reported aborted, whose
recording job the writer then does while the next plan runs), so machine load
hits both alike: ``plan_action_ms`` vs ``plain_plan_action_ms`` (medians of
wall time), ``plan_slowdown_pct`` (the median over the pairs of recorded /
plain, minus 1, in %; target <= 5), ``plan_cpu_ms`` vs ``plain_plan_cpu_ms``
(CPU time of the whole server process, every thread, during a PlanAction:
mean over the plans; unlike wall time it does not grow with the machine's
load) and ``plan_cpu_overhead_pct``, and ``update_region_ms`` /
``process_observation_ms`` on both.
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import time
from pathlib import Path

import numpy as np

BENCH_YAML = """
search_region: {octree_size: 32, res: 0.1, region_size: [3.2, 3.2, 2.4], center: [0.0, 0.0, 1.2]}
objects: [{id: cup, size: 0.126}, {id: book, size: 0.126}]
detectors:
  cup: {fov_deg: 60, near: 0.2, far: 2.0, true_positive: 0.9, false_positive: 0.01}
  book: {fov_deg: 60, near: 0.2, far: 2.0, true_positive: 0.9, false_positive: 0.01}
view_graph: {num_nodes: 10, sep: 0.4}
planner: {type: pouct, num_sims: 200, max_depth: 10}
seed: 0
"""
TARGETS = {"update_region_ms": 150.0, "process_observation_ms": 20.0}


def bench_cloud(n: int, seed: int) -> np.ndarray:
    """``n`` float32 points on a floor, two tables and a wall of a 3.2 x 3.2 x 2.4 m region."""
    rng = np.random.default_rng(seed)
    parts = [
        ([-1.6, -1.6, 0.0], [1.6, 1.6, 0.02], 0.4),
        ([0.3, -0.8, 0.7], [1.2, 0.4, 0.75], 0.2),
        ([-1.0, 0.5, 0.4], [-0.2, 1.3, 0.45], 0.2),
        ([1.55, -1.6, 0.0], [1.6, 1.6, 2.4], 0.2),
    ]
    counts = [int(n * w) for _, _, w in parts]
    counts[0] += n - sum(counts)
    return np.concatenate(
        [rng.uniform(lo, hi, size=(c, 3)) for (lo, hi, _), c in zip(parts, counts)]
    ).astype(np.float32)


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return round(statistics.median(times), 2)


def _core_times(server, robot: str, clouds, poses, repeats: int) -> dict:
    """The same calls on the in-process core agent, without gRPC (what the wire adds = the difference)."""
    from genmos.octree.observation import Detection

    entry = server.registry.get(robot)
    agent = entry.agent
    det = [Detection("cup", 0.9, box_center=(0.0, 0.0, 0.8), box_size=(0.126, 0.126, 0.126))]
    arrays = [p.as_array() for p in poses]
    i, j = iter(range(10**9)), iter(range(10**9))
    with entry.lock:
        return {
            "core_update_region_ms": _median_ms(lambda: agent.update_region(clouds[next(i) % len(clouds)]), repeats),
            "core_process_observation_ms": _median_ms(lambda: agent.update(arrays[next(j) % len(arrays)], det), repeats),
        }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object (the default output)")
    parser.add_argument("--address", default=None, help="bench a running server (default: in-process)")
    parser.add_argument("--points", type=int, default=100_000, help="points per UpdateSearchRegion cloud")
    parser.add_argument("--repeats", type=int, default=15, help="repeats per measurement")
    parser.add_argument("--plan-repeats", type=int, default=7, help="repeats of PlanAction")
    parser.add_argument("--num-sims", type=int, default=200, help="POUCT simulations per PlanAction")
    parser.add_argument("--no-recording", action="store_true", help="skip the recording-on variant")
    parser.add_argument("--record-repeats", type=int, default=31, help="PlanAction pairs of the recording variant")


START_POSE = ((-1.3, -1.3, 1.2), (0.0, 0.0, 0.3826834, 0.9238795))  # looks diagonally across


def _setup_agent(c, robot: str, cloud, num_sims: int):
    from genmos.client.types import Pose

    start = Pose(*START_POSE)
    c.create_agent(robot, BENCH_YAML)
    c.update_search_region(robot, cloud, start)
    c.create_planner(robot, num_sims=num_sims)
    c.process_observation(robot, start)
    return start


def _next_region(c, robot: str, clouds, counter) -> None:
    c.update_search_region(robot, clouds[next(counter) % len(clouds)])


def _spawn_server(extra: list[str]):
    """``genmos serve`` in a subprocess on a free loopback port; returns (process, address) once SERVING."""
    import socket
    import subprocess
    import sys

    from grpc_health.v1 import health_pb2, health_pb2_grpc

    from genmos.client.client import GenMOSClient

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "genmos.cli", "serve", "--port", str(port),
                             "--log-level", "WARNING", *extra])
    address = f"127.0.0.1:{port}"
    with GenMOSClient(address) as c:
        c.wait_ready(timeout=300.0)
        stub = health_pb2_grpc.HealthStub(c.channel)
        deadline = time.monotonic() + 300.0
        while stub.Check(health_pb2.HealthCheckRequest(service="")).status != health_pb2.HealthCheckResponse.SERVING:
            if time.monotonic() > deadline:
                proc.kill()
                raise RuntimeError(f"genmos serve at {address} did not become SERVING")
            time.sleep(0.2)
    return proc, address


def _stop_server(proc) -> None:
    import signal

    proc.send_signal(signal.SIGINT)  # graceful: the recorder closes its files
    proc.wait(timeout=120)


def _cpu_s(proc) -> float:
    """CPU seconds (user + system) a process has used so far, every thread."""
    t = proc.cpu_times()
    return t.user + t.system


def _recording_variant(args, clouds) -> dict:
    """The same agent on a plain and on a recording ``genmos serve`` (two processes, so neither
    shares the other's interpreter), the same calls on both, PlanAction timed alternately."""
    import tempfile

    import psutil

    from genmos.client.client import GenMOSClient
    from genmos.client.types import Box3D, Detection, Pose

    det = [Detection("cup", 0.9, Box3D(Pose((0.0, 0.0, 0.8)), (0.126, 0.126, 0.126)))]
    with tempfile.TemporaryDirectory(prefix="genmos-bench-rec-") as tmp:
        servers = {"plain": _spawn_server([]), "rec": _spawn_server(["--record", tmp])}
        try:
            clients = {side: GenMOSClient(addr, timeout=120.0) for side, (_p, addr) in servers.items()}
            times: dict = {"plain": [], "rec": []}
            upd: dict = {}
            obs: dict = {}
            for side, c in clients.items():
                start = _setup_agent(c, "bench", clouds[0], args.num_sims)
                upd[side] = _median_ms(functools.partial(_next_region, c, "bench", clouds, iter(range(10**9))),
                                       args.repeats)
                obs[side] = _median_ms(functools.partial(c.process_observation, "bench", start, det), args.repeats)
            procs = {side: psutil.Process(proc.pid) for side, (proc, _a) in servers.items()}
            cpu: dict = {"plain": 0.0, "rec": 0.0}
            for k in range(args.record_repeats):
                for side in ("plain", "rec") if k % 2 == 0 else ("rec", "plain"):
                    c = clients[side]
                    c0 = _cpu_s(procs[side])
                    t0 = time.perf_counter()
                    action = c.plan_action("bench")
                    times[side].append((time.perf_counter() - t0) * 1e3)
                    cpu[side] += _cpu_s(procs[side]) - c0
                    c.process_observation("bench", start, det, action_id=action.action_id, status="aborted")
            for c in clients.values():
                c.delete_agent("bench")
                c.close()
        finally:
            for proc, _addr in servers.values():
                _stop_server(proc)
        size = sum(f.stat().st_size for f in Path(tmp).glob("*.rrd"))
    p, r = statistics.median(times["plain"]), statistics.median(times["rec"])
    ratio = statistics.median(a / b for a, b in zip(times["rec"], times["plain"]))
    n = args.record_repeats
    return {
        "plan_cpu_ms": round(1e3 * cpu["rec"] / n, 2),
        "plain_plan_cpu_ms": round(1e3 * cpu["plain"] / n, 2),
        "plan_cpu_overhead_pct": round(100.0 * (cpu["rec"] / cpu["plain"] - 1.0), 2),
        "plan_action_ms": round(r, 2),
        "plain_plan_action_ms": round(p, 2),
        "plan_slowdown_pct": round(100.0 * (ratio - 1.0), 2),
        "update_region_ms": upd["rec"],
        "plain_update_region_ms": upd["plain"],
        "process_observation_ms": obs["rec"],
        "plain_process_observation_ms": obs["plain"],
        "plan_pairs": args.record_repeats,
        "rrd_bytes": size,
        "target_slowdown_pct": 5.0,
    }


def run(args: argparse.Namespace) -> int:
    from genmos.client.client import GenMOSClient
    from genmos.client.types import Box3D, Detection, Pose

    server = None
    address = args.address
    if address is None:
        from genmos.server.app import ServerSettings, create_server

        server, port = create_server(ServerSettings(port=0))
        address = f"127.0.0.1:{port}"
    robot = "bench"
    try:
        with GenMOSClient(address, timeout=120.0) as c:
            c.wait_ready()
            c.create_agent(robot, BENCH_YAML)
            start = Pose((-1.3, -1.3, 1.2), (0.0, 0.0, 0.3826834, 0.9238795))  # looks diagonally across
            clouds = [bench_cloud(args.points, seed) for seed in range(3)]
            t0 = time.perf_counter()
            c.update_search_region(robot, clouds[0], start)
            first_region_ms = round((time.perf_counter() - t0) * 1e3, 2)
            c.create_planner(robot, num_sims=args.num_sims)
            c.process_observation(robot, start)  # warm caches (visibility) once
            i = iter(range(10**9))
            update_region_ms = _median_ms(
                lambda: c.update_search_region(robot, clouds[next(i) % len(clouds)]), args.repeats
            )
            det = [Detection("cup", 0.9, Box3D(Pose((0.0, 0.0, 0.8)), (0.126, 0.126, 0.126)))]
            poses = [start, Pose((-1.3, 0.0, 1.2)), Pose((0.0, -1.3, 1.2), (0.0, 0.0, 0.7071068, 0.7071068))]
            j = iter(range(10**9))
            process_observation_ms = _median_ms(
                lambda: c.process_observation(robot, poses[next(j) % len(poses)], det), args.repeats
            )

            plan_times = []
            sims = []
            for _ in range(args.plan_repeats):
                t0 = time.perf_counter()
                action = c.plan_action(robot)
                plan_times.append((time.perf_counter() - t0) * 1e3)
                sims.append(action.stats.get("num_sims", 0))
                c.process_observation(robot, start, action_id=action.action_id, status="aborted")
            get_beliefs_ms = _median_ms(lambda: c.get_object_beliefs(robot, ["cup"], top_k=1000), args.repeats)
            core = _core_times(server, robot, clouds, poses, args.repeats) if server is not None else {}
            c.delete_agent(robot)
    finally:
        if server is not None:
            server.stop(0)
    recording = None if args.no_recording else _recording_variant(args, clouds)
    out = {
        "update_region_ms": update_region_ms,
        "process_observation_ms": process_observation_ms,
        "plan_action_ms": round(statistics.median(plan_times), 2),
        "get_beliefs_ms": get_beliefs_ms,
        "first_region_ms": first_region_ms,
        **core,
        "plan_num_sims": int(statistics.median(sims)),
        "points": args.points,
        "octree_size": 32,
        "repeats": args.repeats,
        "targets": TARGETS,
        "meets_targets": update_region_ms <= TARGETS["update_region_ms"]
        and process_observation_ms <= TARGETS["process_observation_ms"],
        "address": "in-process 127.0.0.1" if args.address is None else args.address,
    }
    if recording is not None:
        out["recording"] = recording
    print(json.dumps(out, indent=None if args.json else 2))
    return 0
