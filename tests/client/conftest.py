"""The shared loopback server (tests/conftest.py) for the client tests."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def server(loopback_server):
    return loopback_server


@pytest.fixture()
def address(server):
    return f"127.0.0.1:{server[1]}"
