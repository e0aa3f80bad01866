"""Items 4 and 7 (SIGTERM): deadlines before commit, request ids for safe retries, UNAVAILABLE on stop."""

from __future__ import annotations

import signal
import threading

import grpc
import pytest
from server_scene import (
    SMALL_YAML,
    START,
    assert_same,
    scene_cloud,
    snapshot,
    start_serve,
    wait_until,
)

from genmos.client import errors as CE
from genmos.client.client import GenMOSClient
from genmos.client.types import Pose
from genmos.server.app import ServerSettings, create_server
from genmos.server.limits import ServerLimits

BIG_YAML = SMALL_YAML.replace("octree_size: 16, res: 0.2", "octree_size: 64, res: 0.05")
LONG_PLAN_YAML = SMALL_YAML.replace("{type: pouct, num_sims: 30, max_depth: 4}", "{type: pouct, planning_time: 20}")


def _wait(pred, timeout=30.0):
    return wait_until(pred, timeout)


def _held(lock) -> bool:
    """True when another thread holds ``lock``."""
    if lock.acquire(blocking=False):
        lock.release()
        return False
    return True


def test_expired_first_region_is_not_applied(server, client):
    srv, _ = server
    client.create_agent("late", BIG_YAML)
    fast = GenMOSClient(client.address, timeout=0.3, retries=0)
    # the build cannot start before the deadline: no timing race
    with srv.registry.get("late").lock, pytest.raises(CE.DeadlineExceededError):
        fast.update_search_region("late", scene_cloud(), START)
    fast.close()
    assert _wait(lambda: srv.gate.active_calls("late") == 0)  # the server finished the call ...
    with pytest.raises(CE.FailedPreconditionError, match="no search region"):  # ... and applied nothing
        client.get_robot_belief("late")
    assert client.update_search_region("late", scene_cloud(), START).created


def test_call_waiting_past_its_deadline_changes_nothing(server, client, ready_agent):
    srv, _ = server
    before = snapshot(client, ready_agent, srv)
    fast = GenMOSClient(client.address, timeout=0.3, retries=0)
    entry = srv.registry.get(ready_agent)
    with entry.lock:  # the agent is busy past the calls' deadlines
        with pytest.raises(CE.DeadlineExceededError):
            fast.update_search_region(ready_agent, scene_cloud(5)[:500] + 0.3)
        with pytest.raises(CE.DeadlineExceededError):
            fast.process_observation(ready_agent, Pose((0.0, 0.0, 1.0)))
        with pytest.raises(CE.DeadlineExceededError):
            fast.create_planner(ready_agent, num_sims=5)
        assert _wait(lambda: srv.gate.active_calls(ready_agent) == 0)
    assert_same(before, snapshot(client, ready_agent, srv))
    fast.close()


def test_request_id_replays_the_first_reply(server, client):
    srv, _ = server
    client.create_agent("idem", SMALL_YAML)
    first = client.update_search_region("idem", scene_cloud(), START, request_id="region-1")
    again = client.update_search_region("idem", scene_cloud(), START, request_id="region-1")
    assert first.created and again == first  # not merged a second time
    with pytest.raises(CE.InvalidArgumentError, match="already used for a different request"):
        client.update_search_region("idem", scene_cloud(1), START, request_id="region-1")
    client.create_planner("idem")
    action = client.plan_action("idem")
    res = client.process_observation("idem", START, action_id=action.action_id, request_id="obs-1")
    before = snapshot(client, "idem", srv)
    assert client.process_observation("idem", START, action_id=action.action_id, request_id="obs-1") == res
    assert_same(before, snapshot(client, "idem", srv))
    with pytest.raises(CE.FailedPreconditionError, match="not in flight"):  # a new id is a new request
        client.process_observation("idem", START, action_id=action.action_id, request_id="obs-2")


class _LostReply(grpc.RpcError):
    def code(self):
        return grpc.StatusCode.UNAVAILABLE

    def details(self):
        return "connection dropped after the server answered"


class _DropFirstReply(grpc.UnaryUnaryClientInterceptor):
    """Delivers the first call of ``method`` to the server, then loses its reply."""

    def __init__(self, method: str):
        self.method, self.calls = method, 0

    def intercept_unary_unary(self, continuation, details, request):
        call = continuation(details, request)
        if details.method.endswith("/" + self.method):
            self.calls += 1
            if self.calls == 1:
                call.result()  # the server applied it
                raise _LostReply()
        return call


@pytest.mark.parametrize("method", ["UpdateSearchRegion", "ProcessObservation"])
def test_sdk_retry_of_an_applied_request_is_not_applied_twice(server, client, method):
    _, port = server
    client.create_agent("retry", SMALL_YAML)
    drop = _DropFirstReply(method)
    flaky = GenMOSClient(f"127.0.0.1:{port}", timeout=30, retries=2, retry_backoff_s=0.01, interceptors=[drop])
    if method == "UpdateSearchRegion":
        # a merge on retry would answer created=False
        assert flaky.update_search_region("retry", scene_cloud(), START).created
    else:
        client.update_search_region("retry", scene_cloud(), START)
        client.create_planner("retry")
        action = client.plan_action("retry")
        # applying it twice would fail: the action is no longer in flight
        res = flaky.process_observation("retry", START, action_id=action.action_id)
        assert not res.done and client.get_robot_belief("retry").state == "planner_set"
    assert drop.calls == 2
    flaky.close()


def test_stop_gives_in_flight_calls_unavailable():
    limits = ServerLimits(max_plans=1)
    srv, port = create_server(ServerSettings(port=0, grace_s=5.0, listen_poll_s=0.1, limits=limits))
    c = GenMOSClient(f"127.0.0.1:{port}", timeout=30, retries=0)
    for rid in ("busy", "queued"):
        c.create_agent(rid, LONG_PLAN_YAML)
        c.update_search_region(rid, scene_cloud(), START)
        c.create_planner(rid)
    got = {}

    def call(name, fn):
        try:
            fn()
            got[name] = "ok"
        except CE.GenMOSClientError as e:
            got[name] = e

    threads = [threading.Thread(target=call, args=(rid, lambda rid=rid: c.plan_action(rid))) for rid in ("busy", "queued")]
    for t in threads:
        t.start()
    assert _wait(lambda: srv.gate.running_plans == 1 and srv.gate.admitted_plans == 2)  # one plans, one waits
    planning = next(rid for rid in ("busy", "queued") if _held(srv.registry.get(rid).lock))
    threads.append(threading.Thread(target=call, args=("belief", lambda: c.get_robot_belief(planning))))
    threads[-1].start()  # waits for the agent the plan holds
    assert _wait(lambda: srv.gate.active_calls() == 3)
    srv.stop()
    for t in threads:
        t.join(10)
    for name in ("busy", "queued", "belief"):
        assert isinstance(got[name], CE.UnavailableError) and "stopping" in got[name].details, got
    c.close()


def test_sigterm_in_flight_plan_gets_unavailable():
    proc, port = start_serve("--log-level", "DEBUG", "--grace", "5")
    try:
        c = GenMOSClient(f"127.0.0.1:{port}", timeout=30, retries=0)
        c.create_agent("sig", LONG_PLAN_YAML)
        c.update_search_region("sig", scene_cloud(), START)
        c.create_planner("sig")
        got = []

        def plan():
            try:
                c.plan_action("sig")
            except CE.GenMOSClientError as e:
                got.append(e)

        t = threading.Thread(target=plan)
        t.start()
        for line in proc.stderr:  # the server has started planning
            if "rpc start robot='sig' method=PlanAction" in line:
                break
        proc.send_signal(signal.SIGTERM)
        t.join(15)
        assert got and isinstance(got[0], CE.UnavailableError) and "stopping" in got[0].details
        assert proc.wait(timeout=20) == 0
        rest = proc.stderr.read()
        assert "rpc robot=sig method=PlanAction status=UNAVAILABLE" in rest and "GenMOS server stopped" in rest
        c.close()
    finally:
        if proc.poll() is None:
            proc.kill()
