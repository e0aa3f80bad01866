"""Fixtures shared across test directories."""

from __future__ import annotations

import pytest

from genmos.server.app import ServerSettings, create_server


@pytest.fixture(scope="session")
def loopback_server():
    """(server, port): one real GenMOS server on 127.0.0.1 (port 0) for the session, shared by the
    client SDK tests (tests/client) and the robot clients' end-to-end tests (tests/clients)."""
    srv, port = create_server(ServerSettings(port=0, max_workers=8))
    yield srv, port
    srv.stop(0)
