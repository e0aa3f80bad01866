"""Property tests (hypothesis) over every RPC's request message, against a live server.

Any request gets OK or a documented status code (never UNKNOWN, INTERNAL or
an unexpected one), and the server stays healthy and keeps serving its agent.
"""

from __future__ import annotations

import grpc
import numpy as np
import pytest
from google.protobuf.duration_pb2 import Duration
from grpc_health.v1 import health_pb2, health_pb2_grpc
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from server_scene import START

from genmos.client.client import GenMOSClient, cloud_pb
from genmos.proto.v1 import (
    action_pb2,
    agent_pb2,
    genmos_service_pb2_grpc,
    geometry_pb2,
    observation_pb2,
)
from genmos.server.app import ServerSettings, create_server
from genmos.server.limits import ServerLimits

S = grpc.StatusCode
COMMON = {S.OK, S.INVALID_ARGUMENT, S.NOT_FOUND, S.FAILED_PRECONDITION, S.RESOURCE_EXHAUSTED}
ALLOWED = {
    "CreateAgent": COMMON | {S.ALREADY_EXISTS},
    "UpdateSearchRegion": COMMON,
    "ProcessObservation": COMMON,
    "CreatePlanner": COMMON,
    "PlanAction": COMMON,
    "GetObjectBeliefs": COMMON,
    "GetRobotBelief": COMMON,
    "DeleteAgent": {S.OK, S.INVALID_ARGUMENT, S.NOT_FOUND},
    "Reset": {S.OK},
    "ListenServer": {S.OK, S.INVALID_ARGUMENT, S.NOT_FOUND, S.RESOURCE_EXHAUSTED},
}
AGENT = "fz"
YAML = """
search_region: {octree_size: 8, res: 0.4, region_size: [3.2, 3.2, 3.2], center: [0.0, 0.0, 1.0]}
objects: [{id: cup}, {id: book}]
view_graph: {num_nodes: 3, num_candidates: 30}
planner: {num_sims: 10, max_depth: 3}
"""
EXAMPLES = settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))


@pytest.fixture(scope="module")
def live():
    limits = ServerLimits(max_planning_time_s=0.2, max_num_sims=100, max_agents=8, lock_wait_s=5.0)
    srv, port = create_server(ServerSettings(port=0, max_workers=4, listen_poll_s=0.1, limits=limits))
    client = GenMOSClient(f"127.0.0.1:{port}", timeout=30, retries=0)
    cloud = np.random.default_rng(0).uniform([-1.6, -1.6, 0.0], [1.6, 1.6, 0.05], (500, 3)).astype(np.float32)

    def ensure_agent():
        """The agent AGENT with a region and a planner (re-made if a fuzzed call deleted it)."""
        if AGENT not in srv.registry.robot_ids():
            client.create_agent(AGENT, YAML)
            client.update_search_region(AGENT, cloud, START)
            client.create_planner(AGENT)

    yield srv, client, genmos_service_pb2_grpc.GenMOSStub(client.channel), ensure_agent
    client.close()
    srv.stop(0)


def _run(live, method: str, request) -> None:
    _, client, raw, ensure_agent = live
    ensure_agent()
    try:
        if method == "ListenServer":
            stream = raw.ListenServer(request, timeout=30)
            next(stream)
            stream.cancel()
        else:
            getattr(raw, method)(request, timeout=30)
        code = S.OK
    except grpc.RpcError as e:
        code = e.code()
        assert "\n" not in (e.details() or "") and len(e.details() or "") <= 1100
    assert code in ALLOWED[method], f"{method} answered {code}"
    health = health_pb2_grpc.HealthStub(client.channel).Check(health_pb2.HealthCheckRequest(service=""), timeout=10)
    assert health.status == health_pb2.HealthCheckResponse.SERVING


# --- strategies ------------------------------------------------------------------------------
any_float = st.one_of(st.floats(-3.0, 3.0), st.floats(), st.sampled_from([0.0, 1.0, -1.0, 1e308, 1e-308]))
ids = st.one_of(st.sampled_from([AGENT, "other", "ghost", "cup", "book"]), st.text(max_size=200))
uint32 = st.integers(0, 2**32 - 1)


@st.composite
def vec3(draw):
    return geometry_pb2.Vec3(x=draw(any_float), y=draw(any_float), z=draw(any_float))


@st.composite
def poses(draw):
    if draw(st.booleans()):  # near-valid: a real position, a (maybe non-unit) quaternion
        q = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
        if draw(st.booleans()) and np.linalg.norm(q) > 0.1:
            q /= np.linalg.norm(q)
        return geometry_pb2.Pose(
            position=geometry_pb2.Vec3(x=draw(st.floats(-2, 2)), y=draw(st.floats(-2, 2)), z=draw(st.floats(0, 2))),
            orientation=geometry_pb2.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        )
    pose = geometry_pb2.Pose()
    if draw(st.booleans()):
        pose.position.CopyFrom(draw(vec3()))
    if draw(st.booleans()):
        pose.orientation.CopyFrom(geometry_pb2.Quaternion(x=draw(any_float), y=draw(any_float),
                                                          z=draw(any_float), w=draw(any_float)))
    return pose


@st.composite
def clouds(draw):
    if draw(st.booleans()):
        n = draw(st.integers(0, 50))
        pts = np.array([[draw(any_float) for _ in range(3)] for _ in range(n)], dtype=np.float64).reshape(-1, 3)
        with np.errstate(over="ignore", invalid="ignore"):
            return cloud_pb(pts.astype(np.float32))
    return geometry_pb2.PointCloud(encoding=draw(st.integers(0, 3)), num_points=draw(uint32),
                                   data=draw(st.binary(max_size=600)))


@st.composite
def detections(draw):
    d = observation_pb2.Detection(label=draw(ids), score=draw(any_float))
    if draw(st.booleans()):
        d.box.CopyFrom(geometry_pb2.Box3D())
        if draw(st.booleans()):
            d.box.center.CopyFrom(draw(poses()))
        if draw(st.booleans()):
            d.box.size.CopyFrom(draw(vec3()))
    return d


yaml_texts = st.one_of(
    st.text(max_size=300),
    st.just(YAML),
    st.builds(lambda k, v: YAML + f"\n{k}: {v}\n", st.sampled_from(["seed", "planner", "objects", "bogus"]),
              st.one_of(st.integers(), st.floats().map(repr), st.text(max_size=20))),
    st.builds(lambda s, r, c: YAML.replace("octree_size: 8, res: 0.4", f"octree_size: {s}, res: {r}")
              .replace("center: [0.0, 0.0, 1.0]", f"center: [{c}, 0, 0]"),
              st.sampled_from([1, 2, 3, 64, 128, 256, "'8'"]), any_float.map(repr), any_float.map(repr)),
)


# --- one property per RPC ---------------------------------------------------------------------
@EXAMPLES
@given(rid=ids, text=yaml_texts)
def test_create_agent(live, rid, text):
    _run(live, "CreateAgent", agent_pb2.CreateAgentRequest(robot_id=rid, config_yaml=text))


@EXAMPLES
@given(rid=ids, cloud=st.none() | clouds(), pose=st.none() | poses(), center=st.none() | vec3(),
       request_id=st.one_of(st.just(""), ids))
def test_update_search_region(live, rid, cloud, pose, center, request_id):
    req = agent_pb2.UpdateSearchRegionRequest(robot_id=rid, request_id=request_id)
    for field, value in (("cloud", cloud), ("camera_pose", pose), ("region_center", center)):
        if value is not None:
            getattr(req, field).CopyFrom(value)
    _run(live, "UpdateSearchRegion", req)


@EXAMPLES
@given(rid=ids, pose=st.none() | poses(), dets=st.lists(detections(), max_size=3), found=st.lists(ids, max_size=3),
       action=st.none() | st.tuples(ids, st.integers(0, 4)), fov=st.booleans(),
       request_id=st.one_of(st.just(""), ids))
def test_process_observation(live, rid, pose, dets, found, action, fov, request_id):
    req = observation_pb2.ProcessObservationRequest(
        robot_id=rid, detections=dets, objects_found=found, return_fov_voxels=fov, request_id=request_id
    )
    if pose is not None:
        req.camera_pose.CopyFrom(pose)
    if action is not None:
        req.action_result.CopyFrom(observation_pb2.ActionResult(action_id=action[0], status=action[1]))
    _run(live, "ProcessObservation", req)


@EXAMPLES
@given(rid=ids, data=st.data())
def test_create_planner(live, rid, data):
    req = agent_pb2.CreatePlannerRequest(robot_id=rid)
    draw = data.draw
    if draw(st.booleans()):
        req.type = draw(st.integers(0, 5))
    if draw(st.booleans()):
        req.planning_time.CopyFrom(Duration(seconds=draw(st.integers(-10, 10**6)), nanos=draw(st.integers(0, 999999999))))
    for key, strat in (("num_sims", uint32), ("max_depth", uint32), ("discount", any_float),
                       ("exploration_const", any_float), ("rollout_policy", st.integers(0, 4)),
                       ("find_facing_tol_deg", any_float)):
        if draw(st.booleans()):
            setattr(req, key, draw(strat))
    _run(live, "CreatePlanner", req)


@EXAMPLES
@given(rid=ids)
def test_plan_action(live, rid):
    _run(live, "PlanAction", action_pb2.PlanActionRequest(robot_id=rid))
    srv, client, _, _ = live
    entry = srv.registry.get(AGENT) if AGENT in srv.registry.robot_ids() else None
    if entry is not None and entry.in_flight is not None:  # close it so the next example can plan
        client.process_observation(AGENT, START, action_id=entry.in_flight.action_id, status="aborted")


@EXAMPLES
@given(rid=ids, obj=st.lists(ids, max_size=3), sel=st.one_of(st.none(), st.tuples(st.just("top_k"), uint32),
       st.tuples(st.just("threshold"), any_float)), level=st.one_of(st.integers(0, 4), uint32))
def test_get_object_beliefs(live, rid, obj, sel, level):
    req = agent_pb2.GetObjectBeliefsRequest(robot_id=rid, object_ids=obj, level=level)
    if sel is not None:
        setattr(req, sel[0], sel[1])
    _run(live, "GetObjectBeliefs", req)


@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
@given(rid=ids, method=st.sampled_from(["GetRobotBelief", "DeleteAgent", "ListenServer", "Reset"]))
def test_robot_id_only_requests(live, rid, method):
    request = {
        "GetRobotBelief": agent_pb2.GetRobotBeliefRequest(robot_id=rid),
        "DeleteAgent": agent_pb2.DeleteAgentRequest(robot_id=rid),
        "ListenServer": agent_pb2.ListenServerRequest(robot_id=rid),
        "Reset": agent_pb2.ResetRequest(),
    }[method]
    _run(live, method, request)


def test_the_agent_still_serves_after_the_fuzzing(live):
    srv, client, _, ensure_agent = live
    ensure_agent()
    client.process_observation(AGENT, START)
    beliefs = client.get_object_beliefs(AGENT, top_k=3)
    assert set(beliefs) == {"cup", "book"} and all(np.all(np.isfinite(b.probs)) for b in beliefs.values())
    assert srv.gate.active_calls() == 0
