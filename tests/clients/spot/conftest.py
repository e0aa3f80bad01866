"""Fixtures: a fake Spot per test, a real GenMOS server per session, the credentials."""

from __future__ import annotations

import pytest
from fake_spot import PASSWORD, USER, FakeSpot


@pytest.fixture(scope="session")
def genmos_server(loopback_server):
    srv, port = loopback_server
    return f"127.0.0.1:{port}", srv


@pytest.fixture()
def fake(tmp_path):
    f = FakeSpot(tmp_path).start()
    yield f
    f.stop()


@pytest.fixture()
def spot_env(monkeypatch):
    monkeypatch.setenv("BOSDYN_CLIENT_USERNAME", USER)
    monkeypatch.setenv("BOSDYN_CLIENT_PASSWORD", PASSWORD)
    return {"BOSDYN_CLIENT_USERNAME": USER, "BOSDYN_CLIENT_PASSWORD": PASSWORD}
