"""Unit tests: the error table and the wire validation (no server)."""

from __future__ import annotations

import grpc
import numpy as np
import pytest

from genmos import errors as E
from genmos.client.client import cloud_pb
from genmos.proto.v1 import agent_pb2, geometry_pb2
from genmos.server import convert as C
from genmos.server.errors import INTERNAL_MESSAGE, status_and_message, status_for


@pytest.mark.parametrize(
    "exc, code",
    [
        (E.InvalidConfigError("x"), grpc.StatusCode.INVALID_ARGUMENT),
        (E.InvalidPointCloudError("x"), grpc.StatusCode.INVALID_ARGUMENT),
        (E.InvalidPoseError("x"), grpc.StatusCode.INVALID_ARGUMENT),
        (E.InvalidKeyError("x"), grpc.StatusCode.INVALID_ARGUMENT),
        (E.UnknownObjectError("x"), grpc.StatusCode.INVALID_ARGUMENT),
        (E.UnknownAgentError("x"), grpc.StatusCode.NOT_FOUND),
        (E.AgentExistsError("x"), grpc.StatusCode.ALREADY_EXISTS),
        (E.AgentNotReadyError("x"), grpc.StatusCode.FAILED_PRECONDITION),
        (E.PlannerNotSetError("x"), grpc.StatusCode.FAILED_PRECONDITION),
        (E.ActionInFlightError("x"), grpc.StatusCode.FAILED_PRECONDITION),
        (E.StaleActionError("x"), grpc.StatusCode.FAILED_PRECONDITION),
        (E.SearchFinishedError("x"), grpc.StatusCode.FAILED_PRECONDITION),
        (E.ResourceLimitError("x"), grpc.StatusCode.RESOURCE_EXHAUSTED),
        (ZeroDivisionError("x"), grpc.StatusCode.INTERNAL),
        (ValueError("x"), grpc.StatusCode.INTERNAL),  # not one of ours: a bug, not bad input
    ],
)
def test_status_table(exc, code):
    assert status_for(exc) is code


def test_every_core_error_class_has_a_code():
    classes = [c for c in vars(E).values() if isinstance(c, type) and issubclass(c, E.GenMOSError)]
    for cls in classes:
        if cls is E.GenMOSError:
            continue
        assert status_for(cls("m")) is not grpc.StatusCode.INTERNAL, cls


def test_internal_hides_details(caplog):
    code, msg = status_and_message(RuntimeError("secret /path/in/stack"), "PlanAction")
    assert code is grpc.StatusCode.INTERNAL and msg == INTERNAL_MESSAGE and "secret" not in msg
    assert any("secret" in r.getMessage() for r in caplog.records)  # logged on the server


def test_cloud_roundtrip_and_nan_points_dropped():
    pts = np.arange(30, dtype=np.float32).reshape(10, 3)
    pts[3] = np.nan
    out = C.cloud_from_proto(cloud_pb(pts))
    assert out.dtype == np.float32 and out.shape == (9, 3)
    assert np.array_equal(out, np.delete(pts, 3, axis=0))
    with pytest.raises(E.InvalidPointCloudError, match="bytes"):
        C.cloud_from_proto(geometry_pb2.PointCloud(encoding=1, num_points=2, data=b"\0" * 12))


def test_quaternion_tolerance_and_renormalization():
    q = C.quat_from_proto(geometry_pb2.Quaternion(x=0, y=0, z=0, w=1.0005), "q")
    assert np.linalg.norm(q) == pytest.approx(1.0)
    with pytest.raises(E.InvalidPoseError, match="unit"):
        C.quat_from_proto(geometry_pb2.Quaternion(x=0, y=0, z=0, w=1.01), "q")
    with pytest.raises(E.InvalidPoseError, match="position and orientation"):
        C.pose_from_proto(geometry_pb2.Pose(position=geometry_pb2.Vec3(x=1)), "p")


def test_planner_overrides_only_set_fields():
    req = agent_pb2.CreatePlannerRequest(robot_id="r", num_sims=0, rollout_policy=agent_pb2.ROLLOUT_POLICY_RANDOM)
    req.planning_time.FromMilliseconds(250)
    assert C.planner_overrides_from_proto(req) == {"num_sims": 0, "planning_time": 0.25, "rollout_policy": "random"}
    assert C.planner_overrides_from_proto(agent_pb2.CreatePlannerRequest(robot_id="r")) == {}
    with pytest.raises(E.InvalidInputError, match="type"):
        C.planner_overrides_from_proto(agent_pb2.CreatePlannerRequest(robot_id="r", type=9))


def test_unexpected_error_is_internal_on_the_wire(server, client, monkeypatch, caplog):
    from genmos.client.errors import InternalError

    srv, _ = server

    def broken(robot_id):
        raise ZeroDivisionError("secret detail")

    monkeypatch.setattr(srv.registry, "get", broken)
    with pytest.raises(InternalError) as exc:
        client.get_robot_belief("anyone")
    assert exc.value.details == INTERNAL_MESSAGE and "secret" not in str(exc.value)
    assert "Traceback" not in exc.value.details
    assert any("secret detail" in r.getMessage() for r in caplog.records)
