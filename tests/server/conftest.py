"""A real loopback GenMOS server (port 0) and fixtures shared by the server tests."""

from __future__ import annotations

import pytest
from server_scene import SMALL_YAML, START, scene_cloud

from genmos.client.client import GenMOSClient
from genmos.server.app import ServerSettings, create_server


@pytest.fixture(scope="session")
def server():
    srv, port = create_server(ServerSettings(port=0, max_workers=8, listen_poll_s=0.2))
    yield srv, port
    srv.stop(0)


@pytest.fixture()
def client(server):
    _, port = server
    c = GenMOSClient(f"127.0.0.1:{port}", timeout=30.0)
    yield c
    c.reset()
    c.close()


@pytest.fixture()
def ready_agent(client):
    """robot 'r1': region sent, planner created, one first observation made."""
    client.create_agent("r1", SMALL_YAML)
    client.update_search_region("r1", scene_cloud(), START)
    client.create_planner("r1")
    client.process_observation("r1", START)
    return "r1"
