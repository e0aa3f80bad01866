"""Scene, config and snapshot helpers of the server tests."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from genmos.client.client import GenMOSClient
from genmos.client.types import Pose

# 16^3 at 0.2 m: a 3.2 x 3.2 x 1.6 m region centered at (0, 0, 0.8)
SMALL_YAML = """
search_region: {octree_size: 16, res: 0.2, region_size: [3.2, 3.2, 1.6], center: [0.0, 0.0, 0.8]}
objects:
  - {id: cup, size: 0.2}
  - {id: book, size: 0.2}
detectors:
  cup: {fov_deg: 60, near: 0.2, far: 2.0, true_positive: 0.9, false_positive: 0.01}
  book: {fov_deg: 60, near: 0.2, far: 2.0, true_positive: 0.9, false_positive: 0.01}
view_graph: {num_nodes: 6, sep: 0.4, num_candidates: 100}
planner: {type: pouct, num_sims: 30, max_depth: 4}
seed: 3
"""
START = Pose((-1.2, -1.2, 1.0))  # looks along +x


def box_points(rng, lo, hi, n) -> np.ndarray:
    return rng.uniform(lo, hi, size=(n, 3)).astype(np.float32)


def scene_cloud(seed: int = 0) -> np.ndarray:
    """A floor and two table-like boxes, world frame, float32 (N, 3)."""
    rng = np.random.default_rng(seed)
    return np.concatenate(
        [
            box_points(rng, [-1.6, -1.6, 0.0], [1.6, 1.6, 0.02], 3000),
            box_points(rng, [0.4, -0.6, 0.0], [1.0, 0.2, 0.7], 1500),
            box_points(rng, [-0.8, 0.6, 0.0], [-0.2, 1.2, 0.5], 1500),
        ]
    )


def snapshot(client: GenMOSClient, robot_id: str, server=None):
    """Everything observable about an agent: all nonzero belief voxels + the robot belief.

    With ``server`` (the in-process GenMOSServer) also what the wire does not show:
    the occupancy grid and its version, the config (planner section included), the
    planner object and the action in flight.
    """
    beliefs = client.get_object_beliefs(robot_id)
    rb = client.get_robot_belief(robot_id)
    hidden = None
    if server is not None:
        entry = server.registry.get(robot_id)
        with entry.lock:  # the agent's handle reads it where the agent lives (this process or a worker)
            occupied, version, planner_id = entry.agent.probe()
            hidden = (occupied, version, entry.config, planner_id, entry.in_flight)
    return (
        {k: (b.centers.copy(), b.probs.copy(), b.found) for k, b in beliefs.items()},
        (rb.camera_pose, rb.found, rb.state, rb.action_in_flight, rb.graph_nodes.copy(), rb.graph_edges.copy()),
        hidden,
    )


def assert_same(a, b) -> None:
    beliefs_a, robot_a, hidden_a = a
    beliefs_b, robot_b, hidden_b = b
    assert beliefs_a.keys() == beliefs_b.keys()
    for k in beliefs_a:
        assert np.array_equal(beliefs_a[k][0], beliefs_b[k][0])
        assert np.array_equal(beliefs_a[k][1], beliefs_b[k][1])
        assert beliefs_a[k][2] == beliefs_b[k][2]
    assert robot_a[:4] == robot_b[:4]
    assert np.array_equal(robot_a[4], robot_b[4]) and np.array_equal(robot_a[5], robot_b[5])
    assert (hidden_a is None) == (hidden_b is None)
    if hidden_a is not None:
        assert np.array_equal(hidden_a[0], hidden_b[0]), "occupancy changed"
        assert hidden_a[1:] == hidden_b[1:], "occupancy version, config, planner or action in flight changed"


def wait_until(pred, timeout: float = 20.0) -> bool:
    """Poll ``pred`` every 20 ms until it holds (True) or ``timeout`` s pass (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def start_serve(*flags: str) -> tuple[subprocess.Popen, int]:
    """``genmos serve --port 0 *flags`` in a subprocess (stderr piped, text) and the port it logged
    listening on; the caller stops or kills the process."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "genmos.cli", "serve", "--port", "0", *flags],
        cwd=Path(__file__).resolve().parents[2], stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    for line in proc.stderr:
        m = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
        if m:
            return proc, int(m.group(1))
    proc.kill()
    raise AssertionError(f"genmos serve {' '.join(flags)} exited without listening (code {proc.wait()})")
