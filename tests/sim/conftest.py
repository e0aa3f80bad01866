"""One in-process GenMOS server (real gRPC on 127.0.0.1, a free port) shared by the sim tests."""

import pytest

from genmos.sim.trial import connect


@pytest.fixture(scope="session")
def sim_server():
    """(client, address) of a server started once for the session."""
    with connect(None) as (client, address):
        yield client, address
