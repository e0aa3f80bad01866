"""A real loopback server for the client tests."""

from __future__ import annotations

import pytest

from genmos.server.app import ServerSettings, create_server


@pytest.fixture(scope="session")
def server():
    srv, port = create_server(ServerSettings(port=0, max_workers=8))
    yield srv, port
    srv.stop(0)


@pytest.fixture()
def address(server):
    return f"127.0.0.1:{server[1]}"
