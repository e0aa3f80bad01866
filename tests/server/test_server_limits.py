"""Items 2, 3, 6 and 7 (reply size): resource limits, fairness between robots, ids and logs."""

from __future__ import annotations

import logging
import threading

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from server_scene import SMALL_YAML, START, assert_same, scene_cloud, snapshot, wait_until

from genmos.client import errors as CE
from genmos.client.client import GenMOSClient
from genmos.client.loop import SearchLoop
from genmos.client.types import Detection, Observation
from genmos.config import load_agent_config
from genmos.proto.v1 import action_pb2, agent_pb2, genmos_service_pb2_grpc, observation_pb2
from genmos.server.app import ServerSettings, create_server
from genmos.server.limits import MiB, ServerLimits, estimate_agent_bytes


def _wait(pred, timeout=20.0):
    return wait_until(pred, timeout)


def _yaml(octree: int, n_objects: int, planner: str = "{num_sims: 20, max_depth: 3}") -> str:
    objects = ", ".join(f"{{id: o{i}}}" for i in range(n_objects))
    return (f"search_region: {{octree_size: {octree}, res: {3.2 / octree}, region_size: [3.2, 3.2, 1.6], "
            f"center: [0.0, 0.0, 0.8]}}\nobjects: [{objects}]\nplanner: {planner}\n")


@pytest.fixture()
def small_server():
    """A server with small limits (each test gets a fresh one)."""
    servers = []

    def make(**limits):
        srv, port = create_server(ServerSettings(port=0, max_workers=4, listen_poll_s=0.1,
                                                 limits=ServerLimits(**limits)))
        servers.append(srv)
        return srv, GenMOSClient(f"127.0.0.1:{port}", timeout=30, retries=0)

    yield make
    for s in servers:
        s.stop(0)


# --- item 2: memory -----------------------------------------------------------------------------
def test_issue_configs_are_refused_before_any_allocation(server, client):
    srv, _ = server
    before = srv.registry.total_bytes
    with pytest.raises(CE.ResourceExhaustedError, match="2000 objects; the limit is 64"):
        client.create_agent("huge", _yaml(128, 2000))
    big = _yaml(8, 200_000)
    with pytest.raises(CE.ResourceExhaustedError, match=rf"config_yaml has {len(big)} bytes; the limit is 65536"):
        client.create_agent("huge", big)
    with pytest.raises(CE.NotFoundError):
        client.get_robot_belief("huge")
    assert srv.registry.total_bytes == before


def test_memory_budget_per_agent_and_per_server(small_server):
    srv, c = small_server(max_agent_bytes=256 * MiB, max_total_bytes=400 * MiB, max_agents=3)
    fat = estimate_agent_bytes(load_agent_config(_yaml(128, 20)))
    assert fat > 256 * MiB > estimate_agent_bytes(load_agent_config(_yaml(128, 4))) > 150 * MiB
    with pytest.raises(CE.ResourceExhaustedError,
                       match=rf"about {fat / MiB:.1f} MiB \(octree_size 128, 20 objects\); the per-agent limit is 256\.0 MiB"):
        c.create_agent("fat", _yaml(128, 20))
    c.create_agent("a1", _yaml(128, 4))
    c.create_agent("a2", _yaml(128, 4))
    with pytest.raises(CE.ResourceExhaustedError, match=r"server limit is 400\.0 MiB"):
        c.create_agent("a3", _yaml(128, 4))
    c.create_agent("s1", _yaml(8, 1))
    with pytest.raises(CE.ResourceExhaustedError, match="holds 3 agents; the limit is 3"):
        c.create_agent("s2", _yaml(8, 1))
    c.delete_agent("a1")  # room again
    c.create_agent("s2", _yaml(8, 1))
    assert srv.registry.robot_ids() == ["a2", "s1", "s2"]


def test_planner_ceilings(small_server):
    srv, c = small_server(max_planning_time_s=2.0, max_num_sims=500)
    with pytest.raises(CE.ResourceExhaustedError, match="planning_time 600 s is over the server's ceiling of 2 s"):
        c.create_agent("p", _yaml(16, 1, "{planning_time: 600}"))
    with pytest.raises(CE.ResourceExhaustedError, match="num_sims 100000 is over the server's ceiling of 500"):
        c.create_agent("p", _yaml(16, 1, "{num_sims: 100000}"))
    c.create_agent("p", SMALL_YAML)
    c.update_search_region("p", scene_cloud(), START)
    c.create_planner("p")
    before = snapshot(c, "p", srv)
    with pytest.raises(CE.ResourceExhaustedError, match="ceiling of 500"):
        c.create_planner("p", num_sims=501)
    with pytest.raises(CE.ResourceExhaustedError, match="ceiling of 2 s"):
        c.create_planner("p", num_sims=0, planning_time=3.0)
    assert_same(before, snapshot(c, "p", srv))


# --- item 7: reply size --------------------------------------------------------------------------
def test_belief_reply_is_bounded(server, client):
    client.create_agent("big", _yaml(128, 4))
    client.update_search_region("big", scene_cloud(), START)
    with pytest.raises(CE.ResourceExhaustedError, match=r"carry \d+ voxels; the limit is 2000000: ask for top_k"):
        client.get_object_beliefs("big")
    with pytest.raises(CE.ResourceExhaustedError, match="carry 4000000 voxels"):
        client.get_object_beliefs("big", top_k=1_000_000)
    top = client.get_object_beliefs("big", top_k=1000)
    assert all(len(b.probs) == 1000 for b in top.values())
    coarse = client.get_object_beliefs("big", level=2)  # 32^3 nodes per object fit
    assert all(b.probs.sum() == pytest.approx(1.0, abs=1e-3) for b in coarse.values())
    assert len(client.get_object_beliefs("big", ["o0"], threshold=1e-6)["o0"].probs) > 0
    client.delete_agent("big")


# --- item 3: fairness ----------------------------------------------------------------------------
def _health(port) -> int:
    with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
        return health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(service=""), timeout=10).status


def test_one_robot_cannot_take_every_worker(small_server):
    srv, c = small_server()  # 4 workers: one robot gets at most 3 at once
    port = int(c.address.rsplit(":", 1)[1])
    for rid in ("a", "b"):
        c.create_agent(rid, SMALL_YAML)
        c.update_search_region(rid, scene_cloud(), START)
    entry = srv.registry.get("a")
    errors = []

    def call_a():
        try:
            c.get_robot_belief("a")
        except CE.GenMOSClientError as e:
            errors.append(e)

    with entry.lock:  # robot a's agent is busy (as during a long plan)
        waiting = [threading.Thread(target=call_a) for _ in range(3)]
        for t in waiting:
            t.start()
        assert _wait(lambda: srv.gate.active_calls("a") == 3)
        with pytest.raises(CE.ResourceExhaustedError, match="robot a already has 3 calls in progress; the limit is 3"):
            c.get_object_beliefs("a", top_k=1)
        # the last worker serves everybody else
        assert c.get_robot_belief("b").state == "ready"
        assert _health(port) == health_pb2.HealthCheckResponse.SERVING
    for t in waiting:
        t.join(20)
    assert errors == [] and srv.gate.active_calls() == 0


def test_long_plans_are_capped_and_others_still_answer(small_server):
    srv, c = small_server(max_plans=1, max_plan_queue=2)
    port = int(c.address.rsplit(":", 1)[1])
    for rid in ("p1", "p2", "p3", "b"):
        c.create_agent(rid, _yaml(16, 1, "{planning_time: 20}"))
        c.update_search_region(rid, scene_cloud(), START)
        c.create_planner(rid)
    outcome = {}

    def plan(rid):
        try:
            c.plan_action(rid)
            outcome[rid] = "planned"
        except CE.GenMOSClientError as e:
            outcome[rid] = e.code

    threads = [threading.Thread(target=plan, args=(rid,)) for rid in ("p1", "p2")]
    for t in threads:
        t.start()
    assert _wait(lambda: srv.gate.admitted_plans == 2 and srv.gate.running_plans == 1)  # one plans, one waits
    with pytest.raises(CE.ResourceExhaustedError, match="2 PlanActions are running or queued; the server limit is 2"):
        c.plan_action("p3")
    assert c.get_robot_belief("b").state == "planner_set"
    assert _health(port) == health_pb2.HealthCheckResponse.SERVING
    c.delete_agent("p1")  # a deleted agent's plan stops at once (or, waiting, finds its agent gone)
    c.delete_agent("p2")
    for t in threads:
        t.join(20)
    assert outcome == {"p1": grpc.StatusCode.NOT_FOUND, "p2": grpc.StatusCode.NOT_FOUND}
    assert srv.gate.admitted_plans == 0


class _StillRobot:
    """A robot that stands still: the search loop's transport is the real client."""

    def camera_pose(self):
        return START

    def region_cloud(self):
        return scene_cloud()

    def observe(self):
        return Observation()

    def move_to(self, action):
        return True

    def signal_find(self, action):
        return []

    def stop(self):
        pass


def test_search_loop_raises_a_refused_stream(small_server):
    srv, c = small_server(max_streams_per_robot=1)
    c.create_agent("busy", SMALL_YAML)
    held = c.listen_server("busy")
    next(iter(held))
    c.delete_agent("busy")  # the agent goes, the stream with it
    assert _wait(lambda: srv.registry.num_streams == 0)
    other = GenMOSClient(c.address, timeout=30)
    streams = []
    real_listen = other.listen_server

    def listen_twice(rid):  # another process of the same robot already listens
        s = real_listen(rid)
        next(iter(s))
        streams.append(s)
        return real_listen(rid)

    other.listen_server = listen_twice
    loop = SearchLoop(other, _StillRobot(), "busy", SMALL_YAML, max_steps=2, listen=True)
    with pytest.raises(CE.ResourceExhaustedError, match="per-robot limit is 1"):
        loop.run()
    with pytest.raises(CE.NotFoundError):  # the loop cleaned up its agent
        c.get_robot_belief("busy")
    other.close()


# --- item 6: ids, messages, logs -----------------------------------------------------------------
def _raw(c: GenMOSClient):
    return genmos_service_pb2_grpc.GenMOSStub(c.channel)


def _requests(rid: str):
    return [
        ("CreateAgent", agent_pb2.CreateAgentRequest(robot_id=rid, config_yaml=SMALL_YAML)),
        ("UpdateSearchRegion", agent_pb2.UpdateSearchRegionRequest(robot_id=rid)),
        ("ProcessObservation", observation_pb2.ProcessObservationRequest(robot_id=rid)),
        ("CreatePlanner", agent_pb2.CreatePlannerRequest(robot_id=rid)),
        ("PlanAction", action_pb2.PlanActionRequest(robot_id=rid)),
        ("GetObjectBeliefs", agent_pb2.GetObjectBeliefsRequest(robot_id=rid)),
        ("GetRobotBelief", agent_pb2.GetRobotBeliefRequest(robot_id=rid)),
        ("DeleteAgent", agent_pb2.DeleteAgentRequest(robot_id=rid)),
    ]


@pytest.mark.parametrize(
    "rid", ["x" * 16384, "r1\nrpc robot=admin method=Reset status=OK", "a b", "é", "x" * 129, ""],
    ids=["16KB", "newline", "space", "non-ascii", "129", "empty"],
)
def test_one_id_rule_on_every_rpc_with_short_escaped_messages(server, client, caplog, rid):
    raw = _raw(client)
    caplog.set_level(logging.INFO, logger="genmos.server.rpc")
    for method, req in _requests(rid):
        with pytest.raises(grpc.RpcError) as e:
            getattr(raw, method)(req, timeout=10)
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT, method
        details = e.value.details()
        assert "robot_id must be 1..128 chars of [A-Za-z0-9_.-]" in details and len(details) < 400
        assert "\n" not in details
    with pytest.raises(grpc.RpcError) as e:
        next(iter(raw.ListenServer(agent_pb2.ListenServerRequest(robot_id=rid), timeout=10)))
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    lines = [r.getMessage() for r in caplog.records if r.name == "genmos.server.rpc"]
    assert len(lines) >= 9
    assert all("\n" not in m and len(m) < 300 for m in lines)


def test_other_ids_and_labels_follow_the_rule(server, client, ready_agent):
    srv, _ = server
    before = snapshot(client, ready_agent, srv)
    long = "c" * 20000
    for call, field in (
        (lambda: client.process_observation(ready_agent, START, [Detection(long)]), "detections[0].label"),
        (lambda: client.process_observation(ready_agent, START, objects_found=["cup\nx"]), "objects_found[0]"),
        (lambda: client.get_object_beliefs(ready_agent, [long]), "object_ids[0]"),
        (lambda: client.process_observation(ready_agent, START, action_id=long), "action_result.action_id"),
        (lambda: client.process_observation(ready_agent, START, request_id="no spaces"), "request_id"),
        (lambda: client.update_search_region(ready_agent, scene_cloud(), request_id=long), "request_id"),
    ):
        with pytest.raises(CE.InvalidArgumentError) as e:
            call()
        assert field in e.value.details and len(e.value.details) < 400 and "\n" not in e.value.details
    assert_same(before, snapshot(client, ready_agent, srv))


def test_20mb_ids_write_short_log_lines(server, client, caplog):
    caplog.set_level(logging.INFO, logger="genmos.server")
    huge = "r" * (20 * 2**20)
    for _ in range(3):
        with pytest.raises(CE.InvalidArgumentError, match=r"\.\.\.\(20971520 chars\)"):
            client.get_robot_belief(huge)
    logged = sum(len(r.getMessage()) for r in caplog.records)
    assert 0 < logged < 3000
