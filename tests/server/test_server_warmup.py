"""The server's warm-up (``genmos.server.app.warm_up``): it really builds, updates and plans with
its tiny agent (no warning), it does the lazy imports the first RPCs would otherwise pay for, a
failing warm-up run still serves, and a core that cannot be imported keeps Health NOT_SERVING."""

from __future__ import annotations

import logging
import subprocess
import sys
import textwrap

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from genmos.server import app
from genmos.server.app import ServerSettings, create_server


def _health(port: int) -> int:
    with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
        return health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(service=""), timeout=10).status


def test_warm_up_runs_its_agent_without_a_warning(monkeypatch, caplog):
    monkeypatch.setattr(app, "_WARM", False)
    with caplog.at_level(logging.WARNING, logger=app.log.name):
        assert app.warm_up() is True
    assert app._WARM is True
    assert not [r for r in caplog.records if "warm-up" in r.getMessage()], caplog.text


def test_warm_up_does_the_lazy_imports_once_per_process():
    """In a fresh interpreter: open3d (ray casting) and pomdp_py (planning) are not loaded by
    importing the server but are after the warm-up; a second call builds no second agent."""
    code = textwrap.dedent("""
        import sys
        from genmos.server import app
        before = {m for m in ("open3d", "pomdp_py") if m in sys.modules}
        import genmos.planner.agent as agent_mod
        built = []
        orig = agent_mod.SearchAgent.__init__
        def counting(self, *a, **k):
            built.append(1)
            orig(self, *a, **k)
        agent_mod.SearchAgent.__init__ = counting
        assert app.warm_up() and app.warm_up()
        after = {m for m in ("open3d", "pomdp_py") if m in sys.modules}
        print(sorted(before), sorted(after), len(built))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.split("\n")[0] == "[] ['open3d', 'pomdp_py'] 1", out.stdout + out.stderr


def test_a_failing_warm_up_run_still_serves(monkeypatch, caplog):
    monkeypatch.setattr(app, "_WARM", False)
    monkeypatch.setattr(app, "_WARM_YAML", "objects: [{id: warm}]\nsearch_region: {octree_size: 7}\n")
    with caplog.at_level(logging.WARNING, logger=app.log.name):
        srv, port = create_server(ServerSettings(port=0))
    try:
        assert _health(port) == health_pb2.HealthCheckResponse.SERVING
        assert any("warm-up run failed" in r.getMessage() for r in caplog.records), caplog.text
    finally:
        srv.stop(0)


def test_a_core_that_cannot_be_imported_keeps_the_server_not_serving(monkeypatch):
    monkeypatch.setattr(app, "_WARM", False)
    monkeypatch.setitem(sys.modules, "genmos.planner.agent", None)  # import raises ImportError
    srv, port = create_server(ServerSettings(port=0))
    try:
        assert _health(port) == health_pb2.HealthCheckResponse.NOT_SERVING
    finally:
        srv.stop(0)
    assert app._WARM is False
