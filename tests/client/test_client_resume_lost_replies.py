"""SearchLoop resume when the server applied a call but its reply was lost (UNAVAILABLE after the fact).

The connection drop is injected by a gRPC client interceptor: the real server handles
the call, then the client sees UNAVAILABLE instead of the reply, as when a server dies
between writing its checkpoint and sending the reply.
"""

from __future__ import annotations

import grpc
import numpy as np
from client_robots import TWO_YAML, BoxWorldRobot

from genmos.client.client import GenMOSClient
from genmos.client.loop import SearchLoop
from genmos.client.types import Find


class _LostReply(grpc.RpcError):
    def code(self):
        return grpc.StatusCode.UNAVAILABLE

    def details(self):
        return "connection lost after the call (injected)"


class DropReplies(grpc.UnaryUnaryClientInterceptor):
    """After the server answered the ``nth`` call of ``method``, the next ``times`` replies of it are lost."""

    def __init__(self, method: str, nth: int, times: int = 1):
        self.method, self.nth, self.times = method, nth, times
        self.calls = 0
        self.dropped = 0

    def intercept_unary_unary(self, continuation, details, request):
        result = continuation(details, request)
        if details.method.endswith("/" + self.method):
            self.calls += 1
            if self.calls >= self.nth and self.dropped < self.times:
                result.result()  # the server handled it
                self.dropped += 1
                raise _LostReply()
        return result


TARGETS = {"cup": (0.9, -1.2, 0.9), "book": (-1.2, 0.6, 0.9)}


def _plan_key(a):
    """An action without its random id part and timing stats."""
    if isinstance(a, Find):
        return "find", a.action_id.split("-")[0], a.object_ids, a.locations
    return "move", a.action_id.split("-")[0], a.goal, a.node_id, a.expected_cost


def _run(address, interceptor=None):
    robot = BoxWorldRobot(TARGETS)
    with GenMOSClient(address, retries=0, interceptors=[interceptor] if interceptor else ()) as client:
        loop = SearchLoop(client, robot, "lost", TWO_YAML, planner={"num_sims": 40}, max_steps=25,
                          keep_agent=True, reconnect_timeout_s=5.0)
        result = loop.run()
        beliefs = {k: (b.centers.tobytes(), b.probs.tobytes()) for k, b in client.get_object_beliefs("lost").items()}
        client.delete_agent("lost")
    return loop, result, beliefs


def test_a_lost_observation_reply_is_resent_and_applied_once(address):
    _, base, base_beliefs = _run(address)
    drop = DropReplies("ProcessObservation", nth=3)
    loop, result, beliefs = _run(address, drop)
    assert drop.dropped == 1 and loop.reconnects == 1
    # the resend got the stored reply: the search is step for step the uninterrupted one
    assert [_plan_key(r.action) for r in result.history] == [_plan_key(r.action) for r in base.history]
    assert beliefs == base_beliefs
    assert result.reason == base.reason and result.found == base.found


def test_a_lost_plan_reply_closes_the_orphan_action_and_plans_again(address):
    drop = DropReplies("PlanAction", nth=2)
    loop, result, _ = _run(address, drop)
    assert drop.dropped == 1 and loop.reconnects == 1
    # the orphan action never reached the loop; the next plan has a later action number
    numbers = [int(r.action.action_id.split("-")[0]) for r in result.history]
    assert numbers[:2] == [1, 3] and numbers == sorted(numbers)
    assert result.steps == len(result.history) and result.reason in ("all_found", "max_steps")
    assert not any(isinstance(r.action, Find) and not r.ok for r in result.history)
    assert np.isfinite(result.planning_time_s)
