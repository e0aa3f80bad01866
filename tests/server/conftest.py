"""A real loopback GenMOS server (port 0) and fixtures shared by the server tests."""

from __future__ import annotations

import pytest
from server_scene import SMALL_YAML, START, scene_cloud

from genmos.client.client import GenMOSClient
from genmos.server.app import ServerSettings, create_server


# modules whose tests run against every agent backend (one shared server per backend); the rest inline
BACKEND_MODULES = {"test_server_bad_inputs", "test_server_lifecycle"}


def pytest_generate_tests(metafunc):
    if "server" in metafunc.fixturenames:
        backends = ["inline", "processes"] if metafunc.module.__name__ in BACKEND_MODULES else ["inline"]
        metafunc.parametrize("server", backends, indirect=True, scope="session")


@pytest.fixture(scope="session")
def server(request):
    """A loopback server whose agents live where ``request.param`` says (genmos.server.backends)."""
    srv, port = create_server(ServerSettings(port=0, max_workers=8, listen_poll_s=0.2, backend=request.param,
                                             agent_workers=2))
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
