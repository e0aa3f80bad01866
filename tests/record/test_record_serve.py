"""``genmos serve --record DIR --view-url URL``: the real command in a subprocess writes the recording
and streams the same to a live Rerun receiver (the package's ``rerun --save``)."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import warnings

from grpc_health.v1 import health_pb2, health_pb2_grpc

from genmos.client.client import GenMOSClient
from genmos.client.types import Pose
from genmos.record.read import read_rows
from genmos.record.view import rerun_executable

CONFIG = """
search_region: {octree_size: 16, res: 0.2, region_size: [3.2, 3.2, 1.6], center: [0.0, 0.0, 0.8]}
objects: [{id: cup, size: 0.2}]
view_graph: {num_nodes: 4, sep: 0.4, num_candidates: 60}
planner: {type: pouct, num_sims: 20, max_depth: 3}
seed: 1
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_serving(client: GenMOSClient, proc) -> None:
    client.wait_ready(timeout=120.0)
    stub = health_pb2_grpc.HealthStub(client.channel)
    while stub.Check(health_pb2.HealthCheckRequest()).status != health_pb2.HealthCheckResponse.SERVING:
        assert proc.poll() is None, "genmos serve exited"
        time.sleep(0.2)


def test_serve_records_to_a_file_and_streams_to_a_viewer(tmp_path):
    import numpy as np

    live = tmp_path / "live.rrd"
    vport, sport = _free_port(), _free_port()
    receiver = subprocess.Popen([rerun_executable(), "--bind", "127.0.0.1", "--port", str(vport), "--save", str(live)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    serve = subprocess.Popen([sys.executable, "-m", "genmos.cli", "serve", "--port", str(sport), "--log-level", "WARNING",
                              "--record", str(tmp_path / "rec"), "--view-url", f"rerun+http://127.0.0.1:{vport}/proxy"])
    try:
        with GenMOSClient(f"127.0.0.1:{sport}", timeout=60.0) as c:
            _wait_serving(c, serve)
            rng = np.random.default_rng(0)
            cloud = (rng.uniform(-1.6, 1.6, (2000, 3)) * [1, 1, 0.01]).astype(np.float32)
            start = Pose((-1.2, -1.2, 1.0))
            c.create_agent("live-1", CONFIG)
            c.update_search_region("live-1", cloud, start)
            c.create_planner("live-1")
            c.process_observation("live-1", start)
            for _ in range(2):
                a = c.plan_action("live-1")
                c.process_observation("live-1", start, action_id=a.action_id, status="aborted")
            c.delete_agent("live-1")
        serve.send_signal(signal.SIGINT)
        assert serve.wait(timeout=60) == 0
    finally:
        if serve.poll() is None:
            serve.kill()
        time.sleep(1.0)  # let the receiver write what it got
        receiver.send_signal(signal.SIGINT)
        try:
            receiver.wait(timeout=30)
        except subprocess.TimeoutExpired:
            receiver.kill()
    (saved,) = (tmp_path / "rec").glob("*.rrd")
    assert saved.name == "live-1.rrd"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a streamed file has no footer: Rerun reads it by scanning
        streamed = read_rows(live)
    on_disk = read_rows(saved)
    for rows in (on_disk, streamed):
        poses = [r for r in rows["world/camera"] if r.get("Transform3D:translation")]
        assert [r["step"] for r in poses] == [0, 1, 2]
        assert [r["step"] for r in rows["planner/num_sims"]] == [1, 2]
        assert len(rows["world/belief/cup"]) == 3
    assert sorted(e for e in on_disk if not e.startswith("__")) == sorted(e for e in streamed if not e.startswith("__"))
    assert not any(e.startswith("truth/") for e in on_disk)  # a real robot's search has no ground truth


def test_recording_off_does_not_load_rerun():
    """The server without --record/--view never imports rerun: its recorder is the no-op object."""
    code = ("import sys\n"
            "from genmos.server.app import ServerSettings, create_server\n"
            "from genmos.record.recorder import NULL_RECORDER\n"
            "server, _ = create_server(ServerSettings(port=0), ready=False)\n"
            "assert server.recorder is NULL_RECORDER\n"
            "server.stop(0)\n"
            "assert 'rerun' not in sys.modules, 'rerun was imported'\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr


def test_an_unreachable_viewer_does_not_lose_the_file(tmp_path):
    """--view-url pointing nowhere: the search and its file are complete anyway."""
    import numpy as np

    from genmos.server.app import ServerSettings, create_server

    server, port = create_server(ServerSettings(port=0, record_dir=str(tmp_path),
                                                view_url=f"rerun+http://127.0.0.1:{_free_port()}/proxy"))
    try:
        with GenMOSClient(f"127.0.0.1:{port}", timeout=60.0) as c:
            cloud = (np.random.default_rng(0).uniform(-1.6, 1.6, (2000, 3)) * [1, 1, 0.01]).astype(np.float32)
            start = Pose((-1.2, -1.2, 1.0))
            c.create_agent("nowhere", CONFIG)
            c.update_search_region("nowhere", cloud, start)
            c.process_observation("nowhere", start)
            c.delete_agent("nowhere")
        server.recorder.flush()
        assert server.recorder.errors == 0
    finally:
        server.stop(0)
    rows = read_rows(tmp_path / "nowhere.rrd")
    assert [r["step"] for r in rows["world/camera"] if r.get("Transform3D:translation")] == [0]
    assert len(rows["world/belief/cup"]) == 1
