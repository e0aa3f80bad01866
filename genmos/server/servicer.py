"""The ``genmos.v1.GenMOS`` servicer: validates wire input, then drives the agent under its lock.

Each handler (1) converts and validates the whole request (``convert``,
``limits``), (2) takes the agent's lock (waiting at most until the call's
deadline), checks the lifecycle precondition, (3) checks that the client is
still there and its deadline has not passed (else nothing is applied:
DEADLINE_EXCEEDED), and (4) calls the agent's operation on its handle
(``genmos.server.backends``: in this process or in a worker), changing
lifecycle state only after the operation succeeded. A handle whose worker
died is restored from its checkpoint by :meth:`GenMOSServicer._recover`
(``CheckpointingServicer``), else the agent is dropped (NOT_FOUND); the call
ends UNAVAILABLE (WorkerLostError), retryable. UpdateSearchRegion and ProcessObservation
with a ``request_id`` answer a repeated request with the stored first reply.
While the server stops, calls (a planning PlanAction too) end UNAVAILABLE.
Handlers raise exceptions; the interceptor maps them to status codes
(``genmos/server/errors.py``).
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time

import numpy as np

from genmos.config import load_agent_config, load_planner_config
from genmos.errors import (
    ActionInFlightError,
    InvalidConfigError,
    InvalidInputError,
    ResourceLimitError,
    UnknownAgentError,
    UnknownObjectError,
)
from genmos.ids import check_id, shown
from genmos.proto.v1 import (
    action_pb2,
    agent_pb2,
    genmos_service_pb2_grpc,
    observation_pb2,
)
from genmos.record.recorder import NULL_RECORDER
from genmos.server import convert as C
from genmos.server.backends import AgentHost, InlineHost
from genmos.server.errors import DeadlinePassedError, ServerStoppingError, WorkerLostError
from genmos.server.limits import ServerLimits
from genmos.server.registry import (
    WAKE,
    AgentEntry,
    AgentRegistry,
    AgentState,
    Event,
    EventType,
    InFlight,
)

log = logging.getLogger("genmos.server")

_STATE_PB = {
    AgentState.CREATED: agent_pb2.AGENT_STATE_CREATED,
    AgentState.READY: agent_pb2.AGENT_STATE_READY,
    AgentState.PLANNER_SET: agent_pb2.AGENT_STATE_PLANNER_SET,
    AgentState.ACTION_IN_FLIGHT: agent_pb2.AGENT_STATE_ACTION_IN_FLIGHT,
    AgentState.DONE: agent_pb2.AGENT_STATE_DONE,
}
_EVENT_PB = {
    EventType.STATUS: agent_pb2.SERVER_EVENT_TYPE_STATUS,
    EventType.REQUEST_UPDATE_SEARCH_REGION: agent_pb2.SERVER_EVENT_TYPE_REQUEST_UPDATE_SEARCH_REGION,
    EventType.AGENT_DELETED: agent_pb2.SERVER_EVENT_TYPE_AGENT_DELETED,
}
_ACTION_STATUS = (observation_pb2.ACTION_STATUS_FINISHED, observation_pb2.ACTION_STATUS_ABORTED)


def _publish_stay(entry, planned) -> None:
    """A hierarchical agent's stay: ask the robot for the local region's cloud (ListenServer)."""
    if hasattr(planned, "center_world"):
        c, size = planned.center_world, planned.size_m
        entry.publish(EventType.REQUEST_UPDATE_SEARCH_REGION,
                      f"search locally: send the cloud of the region centred at {np.round(c, 3).tolist()} "
                      f"of size {np.round(size, 3).tolist()} m",
                      region=(tuple(map(float, c)), tuple(map(float, size))))


def _check_object_ids(ids, known, name: str) -> list[str]:
    ids = list(ids)
    for i, oid in enumerate(ids):
        check_id(oid, f"{name}[{i}]")
    unknown = [i for i in ids if i not in known]
    if unknown:
        raise UnknownObjectError(
            f"{name} names unknown object ids {shown(unknown)} (known: {shown(sorted(known))})"
        )
    return ids


def _request_id(request) -> str | None:
    return check_id(request.request_id, "request_id") if request.request_id else None


def _check_not_expired(context) -> None:
    """Raise DeadlinePassedError when the client left or its deadline passed: nothing may be applied."""
    remaining = context.time_remaining()
    if not context.is_active() or (remaining is not None and remaining <= 0):
        raise DeadlinePassedError("the call's deadline passed before its change was committed; nothing was applied")


def _event_pb(ev: Event) -> agent_pb2.ListenServerResponse:
    msg = agent_pb2.ListenServerResponse(type=_EVENT_PB[ev.type], state=_STATE_PB[ev.state], message=ev.message)
    msg.time.FromNanoseconds(int(ev.time_s * 1e9))
    if ev.region is not None:
        msg.region_center.CopyFrom(C.vec3_to_proto(ev.region[0]))
        msg.region_size.CopyFrom(C.vec3_to_proto(ev.region[1]))
    return msg


class GenMOSServicer(genmos_service_pb2_grpc.GenMOSServicer):
    """Serves every agent of one :class:`AgentRegistry`.

    ``listen_poll_s`` bounds how long a ListenServer stream waits before it
    re-checks that its client is still there, so no worker thread is pinned.
    ``recorder`` (``genmos.record``) is called after each successful region update,
    observation and plan, under the agent's lock (a PlanAction runs inside its
    ``planning()`` context); the default records nothing. ``host`` makes the agents
    (``genmos.server.backends``; default: in this process).
    """

    def __init__(
        self,
        registry: AgentRegistry | None = None,
        listen_poll_s: float = 0.5,
        stopping: threading.Event | None = None,
        recorder=None,
        host: AgentHost | None = None,
    ):
        self.registry = registry or AgentRegistry()
        self.host = host or InlineHost()
        self.limits: ServerLimits = self.registry.limits
        self.listen_poll_s = listen_poll_s
        self.stopping = stopping or threading.Event()
        self.recorder = recorder or NULL_RECORDER

    # --- lifecycle -----------------------------------------------------------------
    def CreateAgent(self, request, context):
        robot_id = C.robot_id_from_proto(request.robot_id)
        self.limits.check_config_text(request.config_yaml)
        config = load_agent_config(request.config_yaml, max_objects=self.limits.max_objects)
        self.limits.check_planner(config.planner.planning_time, config.planner.num_sims, "planner.")
        entry = self.registry.create(robot_id, config)
        return agent_pb2.CreateAgentResponse(
            state=_STATE_PB[entry.state], object_ids=[o.id for o in config.objects]
        )

    def UpdateSearchRegion(self, request, context):
        entry = self.registry.get(request.robot_id)
        request_id = _request_id(request)
        if not request.HasField("cloud"):
            raise InvalidInputError("cloud is required")
        cloud = C.cloud_from_proto(request.cloud)
        pose = C.pose_from_proto(request.camera_pose, "camera_pose") if request.HasField("camera_pose") else None
        center = C.vec3_from_proto(request.region_center, "region_center") if request.HasField("region_center") else None
        fingerprint = entry.replays.fingerprint(request) if request_id else b""
        with self._locked(entry, context):
            if request_id and (reply := entry.replays.lookup(request_id, fingerprint)) is not None:
                return reply
            if entry.agent is None:
                if pose is None:
                    raise InvalidInputError("camera_pose is required on the first UpdateSearchRegion")
                config = entry.config
                if center is not None or config.search_region.center is None:
                    # the region center: region_center, else the camera position; validated like the config
                    try:
                        config = config.with_center(tuple((center if center is not None else pose[:3]).tolist()))
                    except InvalidConfigError as e:
                        how = "region_center" if center is not None else "the camera position (center: null)"
                        raise InvalidConfigError(f"with the region centred at {how}: {e}") from None
                agent, inside, warnings = self.host.create(entry.robot_id, config, cloud, pose)
                try:
                    _check_not_expired(context)
                    self._alive(entry)
                except BaseException:
                    agent.close()
                    raise
                entry.agent, entry.config = agent, config
                entry.settle()
                created = True
            else:
                if center is not None:
                    raise InvalidInputError("region_center can only be set on the first UpdateSearchRegion")
                _check_not_expired(context)
                inside, warnings = entry.agent.region_update(cloud, pose)
                created = False
            self.recorder.region(entry, cloud, created)
            reply = agent_pb2.UpdateSearchRegionResponse(
                state=_STATE_PB[entry.state], created=created, num_points=len(cloud),
                num_points_inside=inside, warnings=warnings,
            )
            if request_id:
                entry.replays.store(request_id, fingerprint, reply)
            return reply

    def CreatePlanner(self, request, context):
        entry = self.registry.get(request.robot_id)
        overrides = C.planner_overrides_from_proto(request)
        with self._locked(entry, context):
            agent = entry.require_agent()
            if entry.in_flight is not None:
                raise ActionInFlightError(
                    f"action {entry.in_flight.action_id} is in flight; report it before replacing the planner"
                )
            planner_config = load_planner_config(entry.config.planner, overrides)
            self.limits.check_planner(planner_config.planning_time, planner_config.num_sims, "")
            _check_not_expired(context)
            agent.set_planner(planner_config)
            entry.config = entry.config.model_copy(update={"planner": planner_config})
            entry.settle()
            return agent_pb2.CreatePlannerResponse(
                state=_STATE_PB[entry.state], type=C.PLANNER_TYPE_OF_NAME[planner_config.type]
            )

    def DeleteAgent(self, request, context):
        self.registry.delete(request.robot_id)
        self.recorder.close_agent(request.robot_id)
        return agent_pb2.DeleteAgentResponse()

    def Reset(self, request, context):
        num_deleted = self.registry.reset()
        self.recorder.close_agents()
        return agent_pb2.ResetResponse(num_deleted=num_deleted)

    # --- observe / plan ----------------------------------------------------------------
    def ProcessObservation(self, request, context):
        entry = self.registry.get(request.robot_id)
        request_id = _request_id(request)
        known = {o.id for o in entry.config.objects}
        if not request.HasField("camera_pose"):
            raise InvalidInputError("camera_pose is required")
        pose = C.pose_from_proto(request.camera_pose, "camera_pose")
        detections = [
            C.detection_from_proto(d, known, f"detections[{i}]") for i, d in enumerate(request.detections)
        ]
        found = _check_object_ids(request.objects_found, known, "objects_found")
        result = request.action_result if request.HasField("action_result") else None
        if result is not None:
            check_id(result.action_id, "action_result.action_id")
            if result.status not in _ACTION_STATUS:
                raise InvalidInputError(
                    "action_result.status must be ACTION_STATUS_FINISHED or ACTION_STATUS_ABORTED, got "
                    f"{result.status}"
                )
        fingerprint = entry.replays.fingerprint(request) if request_id else b""
        with self._locked(entry, context):
            if request_id and (reply := entry.replays.lookup(request_id, fingerprint)) is not None:
                return reply
            agent = entry.require_agent()
            planned = aborted = None
            if result is not None:
                flight = entry.require_in_flight(result.action_id)
                if result.status == observation_pb2.ACTION_STATUS_FINISHED:
                    planned = flight.planned
                else:
                    aborted = flight.planned
            _check_not_expired(context)
            summary, warnings = agent.observe(pose, detections, found, planned, aborted,
                                              bool(request.return_fov_voxels))
            if result is not None:
                entry.in_flight = None
            entry.settle()
            self.recorder.observation(entry, pose, detections, found, planned)
            resp = observation_pb2.ProcessObservationResponse(
                found=list(agent.found), done=bool(agent.done), num_visible=int(summary.num_visible),
                warnings=warnings,
            )
            for oid in agent.object_ids:
                resp.objects.add(object_id=oid, num_labeled=int(summary.num_labeled.get(oid, 0)))
            if request.return_fov_voxels:
                resp.fov_voxels.CopyFrom(
                    C.voxels_to_proto(summary.visible_world, entry.config.search_region.res)
                )
            if request_id:
                entry.replays.store(request_id, fingerprint, resp)
            return resp

    def PlanAction(self, request, context):
        entry = self.registry.get(request.robot_id)
        with self._locked(entry, context), self.recorder.planning():  # the recorder's writer waits meanwhile
            agent = entry.require_can_plan()
            t0 = time.perf_counter()
            planned, warnings = agent.plan(
                cancel=lambda: entry.deleted or self.stopping.is_set() or not context.is_active()
            )
            elapsed = time.perf_counter() - t0
            self._alive(entry)
            if not context.is_active():
                # the client left (cancelled / deadline): nobody will execute or report this action
                log.info("PlanAction for %s abandoned by its client after %.2f s", entry.robot_id, elapsed)
                return action_pb2.PlanActionResponse()
            action_id = entry.new_action_id()
            entry.in_flight = InFlight(action_id=action_id, planned=planned)
            entry.settle()
            self.recorder.plan(entry, planned, elapsed)
            _publish_stay(entry, planned)
            stats = getattr(planned, "stats", {}) or {}
            return action_pb2.PlanActionResponse(
                warnings=warnings,
                action=C.action_to_proto(action_id, planned),
                stats=action_pb2.PlanStats(
                    num_sims=int(stats.get("num_sims", 0)),
                    planning_time=C.duration_from_seconds(float(stats.get("planning_time_s", elapsed))),
                    max_depth=int(stats.get("max_depth", 0)),
                ),
            )

    # --- queries -----------------------------------------------------------------------
    def GetObjectBeliefs(self, request, context):
        entry = self.registry.get(request.robot_id)
        known = [o.id for o in entry.config.objects]
        ids = _check_object_ids(request.object_ids, set(known), "object_ids") or known
        top_k = threshold = None
        which = request.WhichOneof("selection")
        if which == "top_k":
            if request.top_k < 1:
                raise InvalidInputError("top_k must be >= 1")
            top_k = int(request.top_k)
        elif which == "threshold":
            if not (np.isfinite(request.threshold) and 0.0 <= request.threshold <= 1.0):
                raise InvalidInputError(f"threshold must be in [0, 1], got {request.threshold}")
            threshold = float(request.threshold)
        max_level = int(np.log2(entry.config.search_region.octree_size))
        if request.level > max_level:
            raise InvalidInputError(f"level must be in 0..{max_level}, got {request.level}")
        if top_k is not None:
            cells = (entry.config.search_region.octree_size >> request.level) ** 3
            self.limits.check_reply_voxels(min(top_k, cells) * len(ids))
        with self._locked(entry, context):
            agent = entry.require_agent()
            # without top_k the operation counts the reply before building it (None: over the limit)
            num_voxels, beliefs = agent.belief_voxels(ids, top_k, threshold, int(request.level),
                                                self.limits.max_belief_voxels)
            if beliefs is None:
                self.limits.check_reply_voxels(num_voxels)
            found = set(agent.found)
            resp = agent_pb2.GetObjectBeliefsResponse()
            for oid in ids:
                b = beliefs[oid]
                probs = np.asarray(b.probs, dtype=np.float64)
                centers = np.asarray(b.centers_world).reshape(-1, 3)
                if threshold is None and top_k is None:
                    keep = probs > 0
                    probs, centers = probs[keep], centers[keep]
                order = np.argsort(-probs, kind="stable")
                resp.beliefs.add(
                    object_id=oid,
                    voxels=C.voxels_to_proto(centers[order], b.edge_m),
                    probs=C.f32_bytes(probs[order]),
                    found=oid in found,
                )
            return resp

    def GetRobotBelief(self, request, context):
        entry = self.registry.get(request.robot_id)
        with self._locked(entry, context):
            agent = entry.require_agent()
            rs = agent.robot_state()
            nodes = np.asarray(rs.graph_nodes_world, dtype=np.float32).reshape(-1, 3)
            edges = np.asarray(rs.graph_edges, dtype=np.int32).reshape(-1, 2)
            return agent_pb2.GetRobotBeliefResponse(
                camera_pose=C.pose_to_proto(rs.camera_pose7),
                found=list(rs.found),
                state=_STATE_PB[entry.state],
                action_in_flight=entry.in_flight.action_id if entry.in_flight else "",
                num_graph_nodes=len(nodes),
                graph_nodes=C.f32_bytes(nodes),
                num_graph_edges=len(edges),
                graph_edges=C.i32_bytes(edges),
            )

    # --- server stream -------------------------------------------------------------------
    def ListenServer(self, request, context):
        """Events of one agent until the client leaves or the agent is deleted.

        Waits are bounded by ``listen_poll_s``; a termination callback wakes the
        wait at once, so the worker thread is freed as soon as the client goes.
        """
        entry = self.registry.get(request.robot_id)
        q = entry.subscribe()
        try:
            context.add_callback(lambda: q.put(None))
            yield _event_pb(Event(EventType.STATUS, entry.state, f"listening to {entry.robot_id}"))
            if entry.state is AgentState.CREATED:
                yield _event_pb(
                    Event(EventType.REQUEST_UPDATE_SEARCH_REGION, entry.state, "agent waits for its search region")
                )
            while context.is_active():
                if entry.deleted and q.empty():
                    return
                try:
                    ev = q.get(timeout=self.listen_poll_s)
                except queue.Empty:
                    ev = WAKE
                if self.stopping.is_set():
                    raise ServerStoppingError("the server is stopping; listen again once it is back")
                if ev is WAKE:
                    continue
                if ev is None:
                    return
                yield _event_pb(ev)
                if ev.type is EventType.AGENT_DELETED:
                    return
        finally:
            entry.unsubscribe(q)

    # --- helpers -------------------------------------------------------------------------
    def _alive(self, entry: AgentEntry) -> None:
        if self.stopping.is_set():
            raise ServerStoppingError("the server is stopping; retry once it is back")
        if entry.deleted:
            raise UnknownAgentError(f"agent {entry.robot_id} was deleted")

    @contextlib.contextmanager
    def _locked(self, entry: AgentEntry, context):
        """Hold ``entry.lock``, waiting at most lock_wait_s or until the call's deadline; then check alive."""
        remaining = context.time_remaining()
        wait = self.limits.lock_wait_s if remaining is None else max(0.0, min(remaining, self.limits.lock_wait_s))
        if not entry.lock.acquire(timeout=wait):
            if remaining is not None and remaining <= self.limits.lock_wait_s:
                raise DeadlinePassedError(f"agent {entry.robot_id} stayed busy until the call's deadline; nothing was applied")
            raise ResourceLimitError(f"agent {entry.robot_id} stayed busy for {self.limits.lock_wait_s:g} s (retry later)")
        try:
            self._alive(entry)
            if entry.agent is not None and entry.agent.lost:
                self._recover(entry, WorkerLostError(entry.agent.lost_reason))
            try:
                yield
            except WorkerLostError as e:
                self._recover(entry, e)
        finally:
            entry.lock.release()

    def _recover(self, entry: AgentEntry, error: WorkerLostError) -> None:
        """The agent's worker died (caller holds ``entry.lock``): without checkpoints the agent is
        dropped and NOT_FOUND raised; ``CheckpointingServicer`` restores it and raises WorkerLostError.
        An agent not yet built (its first UpdateSearchRegion failed with its worker) lost nothing."""
        if entry.agent is None:
            raise WorkerLostError(f"{error}; the agent had no state there yet: retry the call")
        msg = (f"{error}; the agent is lost: this server keeps no checkpoints (start it with --state-dir "
               "to survive a worker crash). Create the agent again (CreateAgent)")
        log.error("%s", msg)
        self.registry.lose(entry.robot_id, msg)
        raise UnknownAgentError(msg)

