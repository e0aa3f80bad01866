"""A real loopback GenMOS server (port 0) and fixtures shared by the server tests."""

from __future__ import annotations

import pytest
from server_scene import SMALL_YAML, START, scene_cloud

from genmos.client.client import GenMOSClient
from genmos.server.app import ServerSettings, create_server


def pytest_generate_tests(metafunc):
    # a module that sets SERVER_BACKENDS runs its tests against each of those agent backends (one
    # shared server per backend for the session); the rest run against the inline server
    if "server" in metafunc.fixturenames:
        backends = list(getattr(metafunc.module, "SERVER_BACKENDS", ("inline",)))
        metafunc.parametrize("server", backends, indirect=True, scope="session")


@pytest.fixture(scope="session")
def server(request, tmp_path_factory):
    """A loopback server whose agents live where ``request.param`` says (genmos.server.backends).

    The ray server (a local Ray of 2 CPUs, started once) checkpoints into a temporary state dir,
    so an actor killed by a test is restored.
    """
    ray = request.param == "ray"
    srv, port = create_server(ServerSettings(
        port=0, max_workers=8, listen_poll_s=0.2, backend=request.param, agent_workers=2,
        ray_num_cpus=2 if ray else None, state_dir=str(tmp_path_factory.mktemp("ray-state")) if ray else None,
    ))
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
