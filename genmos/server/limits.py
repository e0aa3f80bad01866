"""Server resource limits: what one request, one agent, one robot and the whole server may use.

:class:`ServerLimits` holds every limit (each a ``genmos serve`` option, see
docs/protocol.md "Limits"). The checks run before anything is allocated:
:func:`estimate_agent_bytes` prices an agent from its config at CreateAgent;
:class:`CallGate` counts concurrent calls per robot, PlanActions and
ListenServer streams so that no robot and no kind of call can take every
worker thread. Every refusal is a ``ResourceLimitError`` (RESOURCE_EXHAUSTED)
naming the value and its limit.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import Counter
from dataclasses import dataclass, fields

import grpc

from genmos.config import AgentConfig
from genmos.errors import InvalidInputError, ResourceLimitError

GiB = 2**30
MiB = 2**20

# Memory model of one agent (measured with tracemalloc, docs/protocol.md "Limits"): a fixed part,
# 9.2 B per cell per object (the float64 belief pyramid) and 40 B per cell for the occupancy,
# the region and the transient arrays of an observation update or a plan.
AGENT_FIXED_BYTES = 24 * MiB
BYTES_PER_CELL_PER_OBJECT = 9.2
BYTES_PER_CELL = 40.0


def estimate_agent_bytes(config: AgentConfig) -> int:
    """Peak memory of an agent built from ``config``, bytes (see the model above)."""
    cells = config.search_region.octree_size ** 3
    return int(AGENT_FIXED_BYTES + cells * (BYTES_PER_CELL_PER_OBJECT * len(config.objects) + BYTES_PER_CELL))


def _fmt_bytes(n: float) -> str:
    return f"{n / GiB:.2f} GiB" if n >= GiB else f"{n / MiB:.1f} MiB"


@dataclass(frozen=True)
class ServerLimits:
    """Every limit of the server with its default (``genmos serve`` flags of the same name)."""

    max_agents: int = 32  # agents on the server
    max_objects: int = 64  # objects per agent config
    max_agent_bytes: int = 4 * GiB  # estimated memory of one agent
    max_total_bytes: int = 12 * GiB  # estimated memory of all agents together
    max_config_bytes: int = 64 * 1024  # CreateAgent config_yaml, UTF-8 bytes
    max_planning_time_s: float = 30.0  # ceiling of planner.planning_time
    max_num_sims: int = 100_000  # ceiling of planner.num_sims
    max_belief_voxels: int = 2_000_000  # voxels in one GetObjectBeliefs reply (16 B each)
    max_calls_per_robot: int = 4  # concurrent unary calls naming one robot_id (at most max_workers - 1)
    max_plans: int = 2  # PlanActions planning at once (about the cores planning may use)
    max_plan_queue: int | None = None  # PlanActions admitted (planning + waiting); None = max_workers // 2
    max_streams_per_robot: int = 2  # open ListenServer streams per robot_id
    max_streams: int = 64  # open ListenServer streams in all (each has its own thread)
    lock_wait_s: float = 30.0  # longest wait for a busy agent (less if the deadline is sooner)

    def validated(self, max_workers: int) -> ServerLimits:
        """These limits with ``max_plan_queue`` resolved and ``max_calls_per_robot`` cut to max_workers - 1;
        InvalidInputError on a value out of range."""
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < float("inf")):
                raise InvalidInputError(f"server limit {f.name} must be a positive number, got {v!r}")
        queue = max(1, max_workers // 2) if self.max_plan_queue is None else int(self.max_plan_queue)
        if queue >= max_workers:
            raise InvalidInputError(
                f"max_plan_queue ({queue}) must be below max_workers ({max_workers}): plans may not take every worker"
            )
        plans = min(int(self.max_plans), queue)
        calls = max(1, min(int(self.max_calls_per_robot), max_workers - 1))  # one robot never takes every worker
        return ServerLimits(**{
            **{f.name: getattr(self, f.name) for f in fields(self)},
            "max_plans": plans, "max_plan_queue": queue, "max_calls_per_robot": calls,
        })

    # --- request checks -----------------------------------------------------------------
    def check_config_text(self, text: str) -> None:
        n = len(text.encode("utf-8", "surrogatepass"))
        if n > self.max_config_bytes:
            raise ResourceLimitError(f"config_yaml has {n} bytes; the limit is {self.max_config_bytes}")

    def check_planner(self, planning_time_s: float, num_sims: int, where: str) -> None:
        if num_sims == 0 and planning_time_s > self.max_planning_time_s:
            raise ResourceLimitError(
                f"{where}planning_time {planning_time_s:g} s is over the server's ceiling of "
                f"{self.max_planning_time_s:g} s"
            )
        if num_sims > self.max_num_sims:
            raise ResourceLimitError(
                f"{where}num_sims {num_sims} is over the server's ceiling of {self.max_num_sims}"
            )

    def check_agent(self, config: AgentConfig) -> int:
        """The agent's estimated bytes, after checking it against max_agent_bytes."""
        est = estimate_agent_bytes(config)
        if est > self.max_agent_bytes:
            raise ResourceLimitError(
                f"the agent would need about {_fmt_bytes(est)} (octree_size {config.search_region.octree_size}, "
                f"{len(config.objects)} objects); the per-agent limit is {_fmt_bytes(self.max_agent_bytes)}"
            )
        return est

    def check_server(self, num_agents: int, total_bytes: int, est: int) -> None:
        """Room for one more agent of ``est`` bytes next to ``num_agents`` using ``total_bytes``."""
        if num_agents >= self.max_agents:
            raise ResourceLimitError(f"the server holds {num_agents} agents; the limit is {self.max_agents}")
        if total_bytes + est > self.max_total_bytes:
            raise ResourceLimitError(
                f"the agent would need about {_fmt_bytes(est)} and the agents on the server "
                f"{_fmt_bytes(total_bytes)}; the server limit is {_fmt_bytes(self.max_total_bytes)}"
            )

    def check_reply_voxels(self, n: int) -> None:
        if n > self.max_belief_voxels:
            raise ResourceLimitError(
                f"the reply would carry {n} voxels; the limit is {self.max_belief_voxels}: ask for top_k, "
                "a threshold, a coarser level or fewer object_ids"
            )


class CallGate:
    """Counters of concurrent calls; each ``enter_*`` raises ResourceLimitError when full.

    Use as context managers: ``with gate.call(robot_id): ...``.
    """

    def __init__(self, limits: ServerLimits):
        self.limits = limits
        self._lock = threading.Lock()
        self._calls: Counter[str] = Counter()
        self._streams: Counter[str] = Counter()
        self._plans = 0  # admitted: planning or waiting for a slot
        self._running = 0
        self._slots = threading.Semaphore(limits.max_plans or 1)

    @contextlib.contextmanager
    def call(self, robot_id: str):
        """A unary call naming ``robot_id`` (at most max_calls_per_robot at once)."""
        with self._lock:
            if self._calls[robot_id] >= self.limits.max_calls_per_robot:
                raise ResourceLimitError(
                    f"robot {robot_id} already has {self._calls[robot_id]} calls in progress; the limit is "
                    f"{self.limits.max_calls_per_robot}"
                )
            self._calls[robot_id] += 1
        try:
            yield
        finally:
            with self._lock:
                self._calls[robot_id] -= 1
                if not self._calls[robot_id]:
                    del self._calls[robot_id]

    @contextlib.contextmanager
    def plan(self, wait_s: float, abandoned=lambda: None):
        """One PlanAction: admitted while fewer than max_plan_queue are (else ResourceLimitError), then
        waits up to ``wait_s`` for one of max_plans planning slots (else DeadlinePassedError).

        ``abandoned()`` is polled while waiting: an exception it returns is raised (client gone, server stopping).
        """
        from genmos.server.errors import DeadlinePassedError

        with self._lock:
            if self._plans >= self.limits.max_plan_queue:
                raise ResourceLimitError(
                    f"{self._plans} PlanActions are running or queued; the server limit is "
                    f"{self.limits.max_plan_queue} (retry later)"
                )
            self._plans += 1
        try:
            end = time.monotonic() + max(0.0, wait_s)
            while not self._slots.acquire(timeout=max(0.0, min(0.1, end - time.monotonic()))):
                exc = abandoned()
                if exc is not None:
                    raise exc
                if time.monotonic() >= end:
                    raise DeadlinePassedError(
                        f"no planning slot freed up within the call's deadline ({self.limits.max_plans} plan at once)"
                    )
            with self._lock:
                self._running += 1
            try:
                yield
            finally:
                with self._lock:
                    self._running -= 1
                self._slots.release()
        finally:
            with self._lock:
                self._plans -= 1

    @contextlib.contextmanager
    def stream(self, robot_id: str):
        """One ListenServer stream (max_streams_per_robot per robot, max_streams in all)."""
        with self._lock:
            if self._streams[robot_id] >= self.limits.max_streams_per_robot:
                raise ResourceLimitError(
                    f"robot {robot_id} has {self._streams[robot_id]} open ListenServer streams; the per-robot "
                    f"limit is {self.limits.max_streams_per_robot}"
                )
            total = sum(self._streams.values())
            if total >= self.limits.max_streams:
                raise ResourceLimitError(
                    f"the server has {total} open ListenServer streams; the limit is {self.limits.max_streams}"
                )
            self._streams[robot_id] += 1
        try:
            yield
        finally:
            with self._lock:
                self._streams[robot_id] -= 1
                if not self._streams[robot_id]:
                    del self._streams[robot_id]

    def active_calls(self, robot_id: str | None = None) -> int:
        """Unary calls in progress (for ``robot_id``, or in all)."""
        with self._lock:
            return self._calls[robot_id] if robot_id is not None else sum(self._calls.values())

    def open_streams(self, robot_id: str | None = None) -> int:
        with self._lock:
            return self._streams[robot_id] if robot_id is not None else sum(self._streams.values())

    @property
    def running_plans(self) -> int:
        """PlanActions planning now."""
        with self._lock:
            return self._running

    @property
    def admitted_plans(self) -> int:
        """PlanActions planning or waiting for a slot."""
        with self._lock:
            return self._plans


class LimitsInterceptor(grpc.ServerInterceptor):
    """Applies a :class:`CallGate` to every GenMOS call: per-robot unary calls, PlanActions, streams."""

    def __init__(self, gate: CallGate, stopping: threading.Event | None = None):
        self.gate = gate
        self.stopping = stopping or threading.Event()

    def intercept_service(self, continuation, handler_call_details):
        from genmos.server.interceptors import method_name, robot_id_of, wrap_handler

        method = method_name(handler_call_details)
        handler = continuation(handler_call_details)
        if method is None:
            return handler
        gate, stopping = self.gate, self.stopping

        def abandoned(context):
            from genmos.server.errors import DeadlinePassedError, ServerStoppingError

            if stopping.is_set():
                return ServerStoppingError("the server is stopping; retry once it is back")
            if not context.is_active():
                return DeadlinePassedError("the client left while the plan waited for a slot")
            return None

        def unary(behavior):
            def wrapped(request, context):
                rid = robot_id_of(request)
                with contextlib.ExitStack() as stack:
                    if rid is not None:
                        stack.enter_context(gate.call(rid))
                    if method == "PlanAction":
                        remaining = context.time_remaining()
                        wait = gate.limits.lock_wait_s if remaining is None else remaining
                        stack.enter_context(gate.plan(wait, lambda: abandoned(context)))
                    return behavior(request, context)

            return wrapped

        def stream(behavior):
            def wrapped(request, context):
                with gate.stream(robot_id_of(request) or ""):
                    yield from behavior(request, context)

            return wrapped

        return wrap_handler(handler, unary=unary, stream=stream)
