"""Fixtures: the fake Viam machine (a subprocess on 127.0.0.1, see ur5e_helpers) and a real GenMOS server."""

from __future__ import annotations

import pytest
from ur5e_helpers import FakeViam


@pytest.fixture()
def fake_viam(tmp_path):
    """Factory: ``fake_viam(secure=False, refuse_moves=[...], drop_on_move=N, extra_labels=[...])``."""
    started = []

    def start(**kw):
        f = FakeViam(tmp_path, **kw)
        started.append(f)
        return f

    yield start
    for f in started:
        f.close()


@pytest.fixture(scope="session")
def genmos_server(loopback_server):
    return f"127.0.0.1:{loopback_server[1]}"
