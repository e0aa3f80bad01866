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
"""

from __future__ import annotations

import enum
import itertools
import queue
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

from genmos.config import AgentConfig
from genmos.errors import (
    ActionInFlightError,
    AgentExistsError,
    AgentNotReadyError,
    PlannerNotSetError,
    ResourceLimitError,
    SearchFinishedError,
    StaleActionError,
    UnknownAgentError,
)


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


@dataclass
class InFlight:
    """The one planned action awaiting its ProcessObservation report."""

    action_id: str
    planned: Any  # genmos.planner PlannedMove | PlannedFind


class AgentEntry:
    """One robot's agent: config, core agent (after the first region), state, lock, subscribers."""

    def __init__(self, robot_id: str, config: AgentConfig):
        self.robot_id = robot_id
        self.config = config
        self.agent = None  # genmos.planner.agent.SearchAgent once READY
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
                f"agent {self.robot_id!r} has no search region yet: call UpdateSearchRegion first"
            )
        return self.agent

    def require_can_plan(self):
        agent = self.require_agent()
        if self._state is S.DONE or agent.done:
            raise SearchFinishedError(f"agent {self.robot_id!r}: every target is already found")
        if self.in_flight is not None:
            raise ActionInFlightError(
                f"agent {self.robot_id!r}: action {self.in_flight.action_id} is still in flight; "
                "report it finished or aborted with ProcessObservation first"
            )
        if not agent.has_planner:
            raise PlannerNotSetError(f"agent {self.robot_id!r} has no planner: call CreatePlanner first")
        return agent

    def require_in_flight(self, action_id: str) -> InFlight:
        if self.in_flight is None:
            raise StaleActionError(f"action {action_id!r} is not in flight (no action is in flight)")
        if self.in_flight.action_id != action_id:
            raise StaleActionError(
                f"action {action_id!r} is not the action in flight ({self.in_flight.action_id})"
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

    def publish(self, type_: EventType, message: str = "") -> None:
        ev = Event(type_, self._state, message)
        with self._subs_lock:
            subs = list(self._subs)
        for q in subs:
            q.put(ev)

    def close(self) -> None:
        """Mark deleted and tell subscribers (their streams end)."""
        self.deleted = True
        self.publish(EventType.AGENT_DELETED, "agent deleted")


class AgentRegistry:
    """Agents keyed by robot_id; thread-safe. A server-wide cap bounds open ListenServer streams."""

    def __init__(self, max_listen_streams: int = 8):
        self._lock = threading.Lock()
        self._agents: dict[str, AgentEntry] = {}
        self.max_listen_streams = max_listen_streams
        self._streams = 0

    def create(self, robot_id: str, config: AgentConfig) -> AgentEntry:
        with self._lock:
            if robot_id in self._agents:
                raise AgentExistsError(f"an agent for robot_id {robot_id!r} already exists (DeleteAgent it first)")
            entry = AgentEntry(robot_id, config)
            self._agents[robot_id] = entry
            return entry

    def get(self, robot_id: str) -> AgentEntry:
        with self._lock:
            entry = self._agents.get(robot_id)
        if entry is None:
            raise UnknownAgentError(f"no agent for robot_id {robot_id!r} (call CreateAgent first)")
        return entry

    def delete(self, robot_id: str) -> None:
        with self._lock:
            entry = self._agents.pop(robot_id, None)
        if entry is None:
            raise UnknownAgentError(f"no agent for robot_id {robot_id!r}")
        entry.close()

    def reset(self) -> int:
        with self._lock:
            entries = list(self._agents.values())
            self._agents.clear()
        for e in entries:
            e.close()
        return len(entries)

    def robot_ids(self) -> list[str]:
        with self._lock:
            return sorted(self._agents)

    def request_region_update(self, robot_id: str, reason: str) -> None:
        """Ask the robot's ListenServer subscribers for a fresh UpdateSearchRegion."""
        self.get(robot_id).publish(EventType.REQUEST_UPDATE_SEARCH_REGION, reason)

    def acquire_stream(self) -> None:
        with self._lock:
            if self._streams >= self.max_listen_streams:
                raise ResourceLimitError(
                    f"too many open ListenServer streams ({self._streams}); the limit is {self.max_listen_streams}"
                )
            self._streams += 1

    def release_stream(self) -> None:
        with self._lock:
            self._streams -= 1

    @property
    def num_streams(self) -> int:
        with self._lock:
            return self._streams
