"""Fixtures of the MOVO client tests: a fake rosbridge MOVO and a real loopback GenMOS server."""

from __future__ import annotations

import pytest
import yaml
from movo_fake import FakeRosbridge

AGENT_YAML = """
search_region: {octree_size: 16, res: 0.2, region_size: [3.2, 3.2, 1.6], center: [1.4, 0.0, 0.8]}
objects: [{id: cat, size: 0.2}]
detectors:
  cat: {fov_deg: 70, aspect: 1.2, near: 0.5, far: 3.0, true_positive: 0.95, false_positive: 0.01}
view_graph: {num_nodes: 6, sep: 0.5, num_candidates: 100, reach_min: [0.0, -1.4, 1.0], reach_max: [2.8, 1.4, 1.5]}
planner: {type: pouct, num_sims: 60, max_depth: 4}
seed: 1
"""
MOVO_SECTION = {
    "robot_id": "movo-test",
    "detection_labels": {"7": "cat"},
    "detection_timeout_s": 1.0,
    "connect_timeout_s": 5,
    "stop_reconnect_timeout_s": 6,
}


@pytest.fixture(scope="session")
def genmos_server(loopback_server):
    return loopback_server


@pytest.fixture()
def server_address(genmos_server):
    return f"127.0.0.1:{genmos_server[1]}"


@pytest.fixture()
def fake():
    f = FakeRosbridge()
    yield f
    f.close()


@pytest.fixture()
def config_file(tmp_path):
    """write(**overrides) -> path of an agent config + ``movo:`` section (overrides replace keys)."""
    def write(**overrides) -> str:
        path = tmp_path / "movo.yaml"
        path.write_text(AGENT_YAML + yaml.safe_dump({"movo": {**MOVO_SECTION, **overrides}}))
        return str(path)
    return write
