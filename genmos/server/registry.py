"""Agent registry and the per-agent lifecycle state machine.

One :class:`AgentEntry` per ``robot_id``; each has its own lock (held by the
servicer for every call that reads or writes the agent) and a set of
ListenServer subscribers. The lifecycle::

    CREATED --region--> READY --planner--> PLANNER_SET --plan--> ACTION_IN_FLIGHT
    ACTION_IN_FLIGHT --observation(action finished|aborted)--> PLANNER_SET
    any state but CREATED --every target found--> DONE

Transitions not in :data:`TRANSITIONS` raise ``RuntimeError`` (a server bug,
mapped to INTERNAL); calls made in the wrong state raise the typed
``PreconditionError`` subclasses before anything changes.

The registry enforces the agent limits of :class:`genmos.server.limits.ServerLimits`
(agents per server, estimated memory per agent and per server) at create time,
and each entry keeps the replies of its last requests that carried a
``request_id`` (:class:`ReplayLog`), so a retried request is answered, not applied twice.
"""

from __future__ import annotations

import enum
import hashlib
import itertools
import queue
import threading
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from genmos.config import AgentConfig
from genmos.errors import (
    ActionInFlightError,
    AgentExistsError,
    AgentNotReadyError,
    InvalidInputError,
    PlannerNotSetError,
    SearchFinishedError,
    StaleActionError,
    UnknownAgentError,
)
from genmos.ids import shown
from genmos.server.limits import CallGate, ServerLimits

WAKE = object()  # put on subscriber queues to make ListenServer re-check the server's state


class AgentState(enum.Enum):
    CREATED = 1
    READY = 2
    PLANNER_SET = 3
    ACTION_IN_FLIGHT = 4
    DONE = 5


S = AgentState
TRANSITIONS: dict[AgentState, frozenset[AgentState]] = {
    S.CREATED: frozenset({S.READY}),
    S.READY: frozenset({S.READY, S.PLANNER_SET, S.DONE}),
    S.PLANNER_SET: frozenset({S.PLANNER_SET, S.ACTION_IN_FLIGHT, S.DONE}),
    S.ACTION_IN_FLIGHT: frozenset({S.ACTION_IN_FLIGHT, S.PLANNER_SET, S.DONE}),
    S.DONE: frozenset({S.DONE}),
}


class EventType(enum.Enum):
    STATUS = 1
    REQUEST_UPDATE_SEARCH_REGION = 2
    AGENT_DELETED = 3


@dataclass(frozen=True)
class Event:
    type: EventType
    state: AgentState
    message: str = ""
    time_s: float = field(default_factory=time.time)
    region: tuple | None = None  # (center (3,), size (3,)) of a requested local region, world m


@dataclass
class InFlight:
    """The one planned action awaiting its ProcessObservation report."""

    action_id: str
    planned: Any  # genmos.planner PlannedMove | PlannedFind


class ReplayLog:
    """Replies to the last ``capacity`` requests that carried a request_id, keyed by that id.

    A request is fingerprinted by the SHA-256 of its deterministic serialization
    without its informational ``stamp``; the same id with a different request is
    InvalidInputError (ids are never reused).
    """

    def __init__(self, capacity: int = 64):
        self.capacity = capacity
        self._replies: OrderedDict[str, tuple[bytes, Any]] = OrderedDict()

    @staticmethod
    def fingerprint(request) -> bytes:
        if request.DESCRIPTOR.fields_by_name.get("stamp") is not None and request.HasField("stamp"):
            request = type(request).FromString(request.SerializeToString())
            request.ClearField("stamp")
        return hashlib.sha256(request.SerializeToString(deterministic=True)).digest()

    def lookup(self, request_id: str, fingerprint: bytes):
        """The reply stored for ``request_id`` (None when new)."""
        hit = self._replies.get(request_id)
        if hit is None:
            return None
        if hit[0] != fingerprint:
            raise InvalidInputError(
                f"request_id {shown(request_id)} was already used for a different request; use a new id"
            )
        return hit[1]

    def store(self, request_id: str, fingerprint: bytes, reply) -> None:
        self._replies[request_id] = (fingerprint, reply)
        while len(self._replies) > self.capacity:
            self._replies.popitem(last=False)


class AgentEntry:
    """One robot's agent: config, core agent (after the first region), state, lock, subscribers."""

    def __init__(self, robot_id: str, config: AgentConfig, est_bytes: int = 0):
        self.robot_id = robot_id
        self.config = config
        self.est_bytes = est_bytes  # estimated memory (limits.estimate_agent_bytes)
        self.replays = ReplayLog()
        self.agent = None  # the agent's handle (genmos.server.backends) once READY
        self.lock = threading.RLock()
        self.in_flight: InFlight | None = None
        self.deleted = False
        self._state = AgentState.CREATED
        self._counter = itertools.count(1)
        self._subs: set[queue.SimpleQueue] = set()
        self._subs_lock = threading.Lock()

    # --- state machine -----------------------------------------------------------
    @property
    def state(self) -> AgentState:
        return self._state

    def transition(self, new: AgentState, message: str = "") -> None:
        """Move to ``new`` (must be allowed); publishes a STATUS event when the state changes."""
        if new not in TRANSITIONS[self._state]:
            raise RuntimeError(f"illegal lifecycle transition {self._state.name} -> {new.name}")
        changed = new is not self._state
        self._state = new
        if changed:
            self.publish(EventType.STATUS, message or f"state {new.name}")

    def settle(self) -> None:
        """State implied by the agent after a write: DONE, ACTION_IN_FLIGHT, PLANNER_SET or READY."""
        if self.agent is None:
            return
        if self.agent.done:
            self.in_flight = None
            self.transition(S.DONE, "every target found")
        elif self.in_flight is not None:
            self.transition(S.ACTION_IN_FLIGHT)
        elif self.agent.has_planner:
            self.transition(S.PLANNER_SET)
        else:
            self.transition(S.READY)

    # --- preconditions (raise before any change) ------------------------------------
    def require_agent(self):
        if self.agent is None:
            raise AgentNotReadyError(
                f"agent {self.robot_id} has no search region yet: call UpdateSearchRegion first"
            )
        return self.agent

    def require_can_plan(self):
        agent = self.require_agent()
        if self._state is S.DONE or agent.done:
            raise SearchFinishedError(f"agent {self.robot_id}: every target is already found")
        if self.in_flight is not None:
            raise ActionInFlightError(
                f"agent {self.robot_id}: action {self.in_flight.action_id} is still in flight; "
                "report it finished or aborted with ProcessObservation first"
            )
        if not agent.has_planner:
            raise PlannerNotSetError(f"agent {self.robot_id} has no planner: call CreatePlanner first")
        return agent

    def require_in_flight(self, action_id: str) -> InFlight:
        if self.in_flight is None:
            raise StaleActionError(f"action {shown(action_id)} is not in flight (no action is in flight)")
        if self.in_flight.action_id != action_id:
            raise StaleActionError(
                f"action {shown(action_id)} is not the action in flight ({self.in_flight.action_id})"
            )
        return self.in_flight

    def new_action_id(self) -> str:
        return f"{next(self._counter)}-{uuid.uuid4().hex[:8]}"

    # --- events ------------------------------------------------------------------
    def subscribe(self) -> queue.SimpleQueue:
        q: queue.SimpleQueue = queue.SimpleQueue()
        with self._subs_lock:
            self._subs.add(q)
        return q

    def unsubscribe(self, q: queue.SimpleQueue) -> None:
        with self._subs_lock:
            self._subs.discard(q)

    @property
    def num_subscribers(self) -> int:
        with self._subs_lock:
            return len(self._subs)

    def publish(self, type_: EventType, message: str = "", region: tuple | None = None) -> None:
        ev = Event(type_, self._state, message, region=region)
        with self._subs_lock:
            subs = list(self._subs)
        for q in subs:
            q.put(ev)

    def wake(self) -> None:
        with self._subs_lock:
            subs = list(self._subs)
        for q in subs:
            q.put(WAKE)

    def close(self, message: str = "agent deleted") -> None:
        """Mark deleted, release the agent's handle and tell subscribers (their streams end)."""
        self.deleted = True
        if self.agent is not None:
            self.agent.close()  # a handle's close never raises (a dead worker has nothing to release)
        self.publish(EventType.AGENT_DELETED, message)


class AgentRegistry:
    """Agents keyed by robot_id (ids already checked by the interceptor); thread-safe.

    ``limits``: agents per server and estimated memory, checked by :meth:`create`
    before the agent exists; ``gate`` counts the calls in progress (the limits interceptor).
    """

    def __init__(self, limits: ServerLimits | None = None):
        self._lock = threading.Lock()
        self._agents: dict[str, AgentEntry] = {}
        self._lost: dict[str, str] = {}  # robot_id -> why its agent was lost (a worker died)
        self.limits = limits or ServerLimits()
        self.gate = CallGate(self.limits)

    @property
    def num_streams(self) -> int:
        """Open ListenServer streams."""
        return self.gate.open_streams()

    def wake_streams(self) -> None:
        """Wake every ListenServer stream (they re-check the server state at once)."""
        with self._lock:
            entries = list(self._agents.values())
        for e in entries:
            e.wake()

    def create(self, robot_id: str, config: AgentConfig) -> AgentEntry:
        est = self.limits.check_agent(config)
        with self._lock:
            if robot_id in self._agents:
                raise AgentExistsError(f"an agent for robot_id {robot_id} already exists (DeleteAgent it first)")
            self.limits.check_server(len(self._agents), self._total_bytes(), est)
            entry = AgentEntry(robot_id, config, est)
            self._agents[robot_id] = entry
            self._lost.pop(robot_id, None)
            return entry

    def adopt(self, entry: AgentEntry) -> None:
        """Add an already built entry (a restored checkpoint) under the server limits."""
        with self._lock:
            if entry.robot_id in self._agents:
                raise AgentExistsError(f"an agent for robot_id {entry.robot_id} already exists")
            self.limits.check_server(len(self._agents), self._total_bytes(), entry.est_bytes)
            self._agents[entry.robot_id] = entry

    def _total_bytes(self) -> int:
        return sum(e.est_bytes for e in self._agents.values())

    @property
    def total_bytes(self) -> int:
        """Estimated memory of every agent, bytes."""
        with self._lock:
            return self._total_bytes()

    def get(self, robot_id: str) -> AgentEntry:
        with self._lock:
            entry = self._agents.get(robot_id)
            lost = self._lost.get(robot_id)
        if entry is None:
            raise UnknownAgentError(lost or f"no agent for robot_id {shown(robot_id)} (call CreateAgent first)")
        return entry

    def lose(self, robot_id: str, message: str) -> None:
        """Drop an agent whose worker died with nothing to restore it from; later calls naming it are
        answered NOT_FOUND with ``message``."""
        with self._lock:
            entry = self._agents.pop(robot_id, None)
            self._lost[robot_id] = message
        if entry is not None:
            entry.close("agent lost: its worker process died")

    def delete(self, robot_id: str) -> None:
        with self._lock:
            entry = self._agents.pop(robot_id, None)
        if entry is None:
            raise UnknownAgentError(f"no agent for robot_id {shown(robot_id)}")
        entry.close()

    def reset(self) -> int:
        with self._lock:
            entries = list(self._agents.values())
            self._agents.clear()
            self._lost.clear()
        for e in entries:
            e.close()
        return len(entries)

    def robot_ids(self) -> list[str]:
        with self._lock:
            return sorted(self._agents)

    def request_region_update(self, robot_id: str, reason: str) -> None:
        """Ask the robot's ListenServer subscribers for a fresh UpdateSearchRegion."""
        self.get(robot_id).publish(EventType.REQUEST_UPDATE_SEARCH_REGION, reason)
