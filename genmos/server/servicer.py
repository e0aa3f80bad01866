"""The ``genmos.v1.GenMOS`` servicer: validates wire input, then drives the agent under its lock.

Each handler (1) converts and validates the whole request (``convert``),
(2) takes the agent's lock, checks the lifecycle precondition, and
(3) calls the core agent, changing lifecycle state only after the core call
succeeded. Handlers raise ``genmos.errors`` exceptions; the interceptor maps
them to status codes (``genmos/server/errors.py``).
"""

from __future__ import annotations

import logging
import queue
import time

import numpy as np

from genmos.config import check_reach_meets_region, load_agent_config, load_planner_config
from genmos.errors import (
    ActionInFlightError,
    InvalidConfigError,
    InvalidInputError,
    UnknownAgentError,
    UnknownObjectError,
)
from genmos.proto.v1 import (
    action_pb2,
    agent_pb2,
    genmos_service_pb2_grpc,
    observation_pb2,
)
from genmos.server import convert as C
from genmos.server.registry import AgentEntry, AgentRegistry, AgentState, Event, EventType, InFlight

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


def _search_agent_class():
    from genmos.planner.agent import SearchAgent  # heavy: imported on first use

    return SearchAgent


def _diagnostics():
    from genmos.planner import diagnostics  # imports the core package: on first use

    return diagnostics


def _check_object_ids(ids, known, name: str) -> list[str]:
    ids = list(ids)
    unknown = [i for i in ids if i not in known]
    if unknown:
        raise UnknownObjectError(f"{name} names unknown object ids {unknown} (known: {sorted(known)})")
    return ids


def _warnings(robot_id: str, rpc: str, fn, *args) -> list[str]:
    """``fn(*args)``'s warning strings, logged at INFO; a failure of the checks is logged and gives
    none (a warning never fails a request the agent has accepted)."""
    try:
        warnings = fn(*args)
    except Exception:
        log.exception("%s %s: computing warnings failed", rpc, robot_id)
        return []
    for w in warnings:
        log.info("%s %s warning: %s", rpc, robot_id, w)
    return warnings


def _event_pb(ev: Event) -> agent_pb2.ListenServerResponse:
    msg = agent_pb2.ListenServerResponse(type=_EVENT_PB[ev.type], state=_STATE_PB[ev.state], message=ev.message)
    msg.time.FromNanoseconds(int(ev.time_s * 1e9))
    return msg


class GenMOSServicer(genmos_service_pb2_grpc.GenMOSServicer):
    """Serves every agent of one :class:`AgentRegistry`.

    ``listen_poll_s`` bounds how long a ListenServer stream waits before it
    re-checks that its client is still there, so no worker thread is pinned.
    """

    def __init__(self, registry: AgentRegistry | None = None, listen_poll_s: float = 0.5):
        self.registry = registry or AgentRegistry()
        self.listen_poll_s = listen_poll_s

    # --- lifecycle -----------------------------------------------------------------
    def CreateAgent(self, request, context):
        robot_id = C.robot_id_from_proto(request.robot_id)
        config = load_agent_config(request.config_yaml)
        entry = self.registry.create(robot_id, config)
        return agent_pb2.CreateAgentResponse(
            state=_STATE_PB[entry.state], object_ids=[o.id for o in config.objects]
        )

    def UpdateSearchRegion(self, request, context):
        entry = self.registry.get(request.robot_id)
        if not request.HasField("cloud"):
            raise InvalidInputError("cloud is required")
        cloud = C.cloud_from_proto(request.cloud)
        pose = C.pose_from_proto(request.camera_pose, "camera_pose") if request.HasField("camera_pose") else None
        center = C.vec3_from_proto(request.region_center, "region_center") if request.HasField("region_center") else None
        with entry.lock:
            self._alive(entry)
            if entry.agent is None:
                if pose is None:
                    raise InvalidInputError("camera_pose is required on the first UpdateSearchRegion")
                config = entry.config
                if center is not None:
                    region = config.search_region.model_copy(update={"center": tuple(center.tolist())})
                    config = config.model_copy(update={"search_region": region})
                region_center = config.search_region.center
                try:
                    check_reach_meets_region(config, pose[:3] if region_center is None else region_center)
                except ValueError as e:
                    how = "region_center" if center is not None else "the camera position (center: null)"
                    raise InvalidConfigError(f"invalid agent config with the region centred at {how}: {e}") from None
                agent = _search_agent_class()(config, cloud, pose)
                entry.agent, entry.config = agent, config
                entry.settle()
                created = True
                inside = _diagnostics().points_inside(agent.region, cloud)
            else:
                if center is not None:
                    raise InvalidInputError("region_center can only be set on the first UpdateSearchRegion")
                agent = entry.agent
                inside = agent.update_region(cloud)
                created = False
            warnings = _warnings(
                entry.robot_id, "UpdateSearchRegion", _diagnostics().region_update_warnings, agent, cloud, inside, pose
            )
            return agent_pb2.UpdateSearchRegionResponse(
                state=_STATE_PB[entry.state], created=created, num_points=len(cloud),
                num_points_inside=inside, warnings=warnings,
            )

    def CreatePlanner(self, request, context):
        entry = self.registry.get(request.robot_id)
        overrides = C.planner_overrides_from_proto(request)
        with entry.lock:
            self._alive(entry)
            agent = entry.require_agent()
            if entry.in_flight is not None:
                raise ActionInFlightError(
                    f"action {entry.in_flight.action_id} is in flight; report it before replacing the planner"
                )
            planner_config = load_planner_config(entry.config.planner, overrides)
            agent.set_planner(planner_config)
            entry.config = entry.config.model_copy(update={"planner": planner_config})
            entry.settle()
            return agent_pb2.CreatePlannerResponse(
                state=_STATE_PB[entry.state], type=C.PLANNER_TYPE_OF_NAME[planner_config.type]
            )

    def DeleteAgent(self, request, context):
        self.registry.delete(request.robot_id)
        return agent_pb2.DeleteAgentResponse()

    def Reset(self, request, context):
        return agent_pb2.ResetResponse(num_deleted=self.registry.reset())

    # --- observe / plan ----------------------------------------------------------------
    def ProcessObservation(self, request, context):
        entry = self.registry.get(request.robot_id)
        known = {o.id for o in entry.config.objects}
        pose = C.pose_from_proto(request.camera_pose, "camera_pose")
        detections = [
            C.detection_from_proto(d, known, f"detections[{i}]") for i, d in enumerate(request.detections)
        ]
        found = _check_object_ids(request.objects_found, known, "objects_found")
        result = request.action_result if request.HasField("action_result") else None
        if result is not None and result.status not in _ACTION_STATUS:
            raise InvalidInputError(
                "action_result.status must be ACTION_STATUS_FINISHED or ACTION_STATUS_ABORTED, got "
                f"{result.status}"
            )
        with entry.lock:
            self._alive(entry)
            agent = entry.require_agent()
            planned = aborted = None
            if result is not None:
                flight = entry.require_in_flight(result.action_id)
                if result.status == observation_pb2.ACTION_STATUS_FINISHED:
                    planned = flight.planned
                else:
                    aborted = flight.planned
            unfound = [oid for oid in agent.object_ids if oid not in set(agent.found)]
            warnings = _warnings(
                entry.robot_id, "ProcessObservation", _diagnostics().observation_warnings, agent, pose, detections,
                unfound,
            )
            summary = agent.update(pose, detections, objects_found=found, action=planned)
            if aborted is not None:
                agent.mark_unreachable(aborted)
            if result is not None:
                entry.in_flight = None
            entry.settle()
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
            return resp

    def PlanAction(self, request, context):
        entry = self.registry.get(request.robot_id)
        with entry.lock:
            self._alive(entry)
            agent = entry.require_can_plan()
            t0 = time.perf_counter()
            planned = agent.plan(cancel=lambda: entry.deleted or not context.is_active())
            elapsed = time.perf_counter() - t0
            self._alive(entry)
            if not context.is_active():
                # the client left (cancelled / deadline): nobody will execute or report this action
                log.info("PlanAction for %s abandoned by its client after %.2f s", entry.robot_id, elapsed)
                return action_pb2.PlanActionResponse()
            warnings = _warnings(entry.robot_id, "PlanAction", _diagnostics().plan_warnings, agent)
            action_id = entry.new_action_id()
            entry.in_flight = InFlight(action_id=action_id, planned=planned)
            entry.settle()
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
        with entry.lock:
            self._alive(entry)
            agent = entry.require_agent()
            beliefs = agent.object_beliefs(ids, top_k=top_k, threshold=threshold, level=int(request.level))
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
        with entry.lock:
            self._alive(entry)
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
        self.registry.acquire_stream()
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
                    continue
                if ev is None:
                    return
                yield _event_pb(ev)
                if ev.type is EventType.AGENT_DELETED:
                    return
        finally:
            entry.unsubscribe(q)
            self.registry.release_stream()

    # --- helpers -------------------------------------------------------------------------
    @staticmethod
    def _alive(entry: AgentEntry) -> None:
        if entry.deleted:
            raise UnknownAgentError(f"agent {entry.robot_id!r} was deleted")

