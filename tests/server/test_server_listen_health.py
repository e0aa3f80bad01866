"""ListenServer streams, health, reflection and graceful stop."""

from __future__ import annotations

import re
import signal
import threading

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
    ProtoReflectionDescriptorDatabase,
)
from server_scene import SMALL_YAML, START, scene_cloud, start_serve, wait_until

from genmos.client.client import GenMOSClient
from genmos.client.errors import NotFoundError, ResourceExhaustedError, UnavailableError
from genmos.server.app import ServerConfigError, ServerSettings, create_server
from genmos.server.limits import ServerLimits


def _wait(pred, timeout=10.0):
    return wait_until(pred, timeout)


def test_listen_events_and_region_request(server, client):
    srv, _ = server
    client.create_agent("l1", SMALL_YAML)
    stream = client.listen_server("l1")
    events = []
    done = threading.Event()

    def consume():
        events.extend(stream)  # appends each event as it arrives
        done.set()

    threading.Thread(target=consume, daemon=True).start()
    assert _wait(lambda: len(events) >= 2)
    assert [e.type for e in events[:2]] == ["status", "request_update_search_region"]
    assert events[0].state == "created" and events[0].time_s > 1.6e9
    client.update_search_region("l1", scene_cloud(), START)
    assert _wait(lambda: any(e.state == "ready" for e in events))
    srv.registry.request_region_update("l1", "view graph exhausted")
    assert _wait(lambda: any(e.message == "view graph exhausted" for e in events))
    assert events[-1].type == "request_update_search_region"
    client.delete_agent("l1")  # the stream ends with agent_deleted
    assert done.wait(10)
    assert events[-1].type == "agent_deleted"
    assert _wait(lambda: srv.registry.num_streams == 0)


def test_disconnect_ends_stream_and_cycles_leave_server_responsive(server, client):
    srv, port = server
    client.create_agent("l2", SMALL_YAML)
    for _ in range(10):
        with GenMOSClient(f"127.0.0.1:{port}") as other:
            stream = other.listen_server("l2")
            first = next(iter(stream))
            assert first.type == "status"
            assert _wait(lambda: srv.registry.num_streams == 1)
        # closing the channel is a client going away
        assert _wait(lambda: srv.registry.num_streams == 0), "stream outlived its client"
    for _ in range(3):  # cancel() also ends it
        stream = client.listen_server("l2")
        it = iter(stream)
        next(it)
        stream.cancel()
        assert list(it) == []
    assert _wait(lambda: srv.registry.num_streams == 0)
    # still responsive: every worker is free
    assert client.create_agent("l3", SMALL_YAML) == ["cup", "book"]
    assert client.update_search_region("l2", scene_cloud(), START).created


def test_listen_stream_limits_per_robot_and_in_all():
    limits = ServerLimits(max_streams_per_robot=1, max_streams=3)
    srv, port = create_server(ServerSettings(port=0, max_workers=4, listen_poll_s=0.1, limits=limits))
    try:
        with GenMOSClient(f"127.0.0.1:{port}") as c:
            for rid in ("x", "y", "z", "w"):
                c.create_agent(rid, SMALL_YAML)
            s1 = c.listen_server("x")
            next(iter(s1))
            with pytest.raises(ResourceExhaustedError, match="per-robot limit is 1"):
                next(iter(c.listen_server("x")))
            # other robots still get their stream: the limit is per robot
            others = [c.listen_server(rid) for rid in ("y", "z")]
            assert all(next(iter(s)).type == "status" for s in others)
            with pytest.raises(ResourceExhaustedError, match="the limit is 3"):
                next(iter(c.listen_server("w")))
            s1.cancel()
            assert _wait(lambda: srv.registry.num_streams == 2)
            assert next(iter(c.listen_server("x"))).type == "status"
            for s in others:
                s.cancel()
    finally:
        srv.stop(0)


def test_health_not_serving_until_ready():
    srv, port = create_server(ServerSettings(port=0), ready=False)
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = health_pb2_grpc.HealthStub(ch)
            for name in ("", "genmos.v1.GenMOS"):
                resp = stub.Check(health_pb2.HealthCheckRequest(service=name), timeout=5)
                assert resp.status == health_pb2.HealthCheckResponse.NOT_SERVING
            srv.set_serving(True)
            resp = stub.Check(health_pb2.HealthCheckRequest(service="genmos.v1.GenMOS"), timeout=5)
            assert resp.status == health_pb2.HealthCheckResponse.SERVING
    finally:
        srv.stop(0)


def test_health_serving_and_reflection(server):
    _, port = server
    with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
        resp = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(service=""), timeout=5)
        assert resp.status == health_pb2.HealthCheckResponse.SERVING
        db = ProtoReflectionDescriptorDatabase(ch)
        services = set(db.get_services())
        assert {"genmos.v1.GenMOS", "grpc.health.v1.Health"} <= services
        fd = db.FindFileContainingSymbol("genmos.v1.GenMOS")
        assert fd.name == "genmos/v1/genmos_service.proto"
        assert "PlanAction" in [m.name for m in fd.service[0].method]


def test_stop_ends_streams_unavailable_and_refuses_calls():
    srv, port = create_server(ServerSettings(port=0, listen_poll_s=0.1))
    c = GenMOSClient(f"127.0.0.1:{port}", timeout=5, retries=0)
    c.create_agent("s", SMALL_YAML)
    events, errors = [], []

    def consume():
        try:
            events.extend(c.listen_server("s"))
        except UnavailableError as e:
            errors.append(e)

    t = threading.Thread(target=consume, daemon=True)
    t.start()
    assert _wait(lambda: len(events) >= 1)
    srv.stop(1.0)
    t.join(10)
    assert not t.is_alive() and errors and "stopping" in errors[0].details
    with pytest.raises(UnavailableError):
        c.get_robot_belief("s")
    c.close()


@pytest.mark.parametrize("sig", [signal.SIGINT])  # SIGTERM: test_server_deadlines.py (with a plan in flight)
def test_genmos_serve_stops_gracefully_on_signal(sig):
    proc, port = start_serve()
    try:
        with GenMOSClient(f"127.0.0.1:{port}", timeout=5) as c:
            c.create_agent("sig", SMALL_YAML)
            with pytest.raises(NotFoundError):
                c.get_robot_belief("nobody")
        proc.send_signal(sig)
        assert proc.wait(timeout=20) == 0
        rest = proc.stderr.read()
        assert "stopped" in rest
        # one log line per RPC: robot, method, status, ms
        assert re.search(r"rpc robot=sig method=CreateAgent status=OK ms=\d", rest)
        assert re.search(r"rpc robot=nobody method=GetRobotBelief status=NOT_FOUND ms=\d", rest)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_streams_never_take_the_unary_workers():
    limits = ServerLimits(max_streams_per_robot=4, max_streams=4, max_calls_per_robot=1)
    srv, port = create_server(ServerSettings(port=0, max_workers=2, listen_poll_s=0.1, limits=limits))
    try:
        with GenMOSClient(f"127.0.0.1:{port}", timeout=10) as c:
            c.create_agent("w", SMALL_YAML)
            streams = [c.listen_server("w") for _ in range(4)]
            assert all(next(iter(s)).type == "status" for s in streams)
            assert srv.registry.num_streams == 4
            # both unary workers are still free: health and calls answer
            with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
                resp = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(service=""), timeout=5)
                assert resp.status == health_pb2.HealthCheckResponse.SERVING
            assert c.create_agent("w2", SMALL_YAML) == ["cup", "book"]
            assert c.reset() == 2
            for s in streams:
                s.cancel()
    finally:
        srv.stop(0)


def test_settings_are_checked_before_binding():
    with pytest.raises(ServerConfigError, match="max_workers"):
        create_server(ServerSettings(port=0, max_workers=1))
    with pytest.raises(ServerConfigError, match="max_plan_queue"):
        create_server(ServerSettings(port=0, max_workers=4, limits=ServerLimits(max_plan_queue=4)))
    with pytest.raises(ServerConfigError, match="positive"):
        create_server(ServerSettings(port=0, limits=ServerLimits(max_agents=0)))
