"""Client SDK: exception tree, conversions, and the import boundary (no server packages)."""

from __future__ import annotations

import subprocess
import sys

import grpc
import numpy as np
import pytest

from genmos.client import errors as CE
from genmos.client.client import GenMOSClient, action_from_pb, cloud_pb
from genmos.client.types import Find, MoveViewpoint
from genmos.proto.v1 import action_pb2, geometry_pb2


class _FakeRpcError(grpc.RpcError):
    def __init__(self, code):
        self._code = code

    def code(self):
        return self._code

    def details(self):
        return "why"


@pytest.mark.parametrize(
    "code, cls, retryable",
    [
        (grpc.StatusCode.UNAVAILABLE, CE.UnavailableError, True),
        (grpc.StatusCode.DEADLINE_EXCEEDED, CE.DeadlineExceededError, True),
        (grpc.StatusCode.INVALID_ARGUMENT, CE.InvalidArgumentError, False),
        (grpc.StatusCode.NOT_FOUND, CE.NotFoundError, False),
        (grpc.StatusCode.ALREADY_EXISTS, CE.AlreadyExistsError, False),
        (grpc.StatusCode.FAILED_PRECONDITION, CE.FailedPreconditionError, False),
        (grpc.StatusCode.RESOURCE_EXHAUSTED, CE.ResourceExhaustedError, False),
        (grpc.StatusCode.INTERNAL, CE.InternalError, False),
        (grpc.StatusCode.PERMISSION_DENIED, CE.PermissionDeniedError, False),
        (grpc.StatusCode.UNAUTHENTICATED, CE.UnauthenticatedError, False),
        (grpc.StatusCode.DATA_LOSS, CE.PersistentError, False),
    ],
)
def test_exception_tree(code, cls, retryable):
    err = CE.from_rpc_error(_FakeRpcError(code), "PlanAction")
    assert type(err) is cls and err.code is code and err.details == "why"
    assert err.retryable is retryable
    assert isinstance(err, CE.RetryableError if retryable else CE.PersistentError)
    assert "PlanAction" in str(err)


def test_unreachable_server_is_retryable():
    with GenMOSClient("127.0.0.1:1", timeout=1.0) as c:
        with pytest.raises(CE.RetryableError):
            c.get_robot_belief("x")
        with pytest.raises(CE.UnavailableError):
            c.wait_ready(timeout=0.3)


def test_cloud_packing():
    pts = np.random.default_rng(0).normal(size=(7, 3))
    msg = cloud_pb(pts)
    assert msg.encoding == geometry_pb2.POINT_CLOUD_ENCODING_XYZ_FLOAT32_LE and msg.num_points == 7
    assert np.array_equal(np.frombuffer(msg.data, "<f4").reshape(7, 3), pts.astype(np.float32))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        cloud_pb(np.zeros((4, 2)))


def test_action_conversion():
    resp = action_pb2.PlanActionResponse(
        action=action_pb2.Action(
            action_id="7-ab",
            find=action_pb2.Find(
                object_ids=["cup"],
                locations=[action_pb2.ObjectLocation(object_id="cup", position=geometry_pb2.Vec3(x=1, y=2, z=3))],
            ),
        ),
        stats=action_pb2.PlanStats(num_sims=5, max_depth=2),
    )
    resp.stats.planning_time.FromMilliseconds(1500)
    a = action_from_pb(resp)
    assert a == Find("7-ab", ("cup",), {"cup": (1.0, 2.0, 3.0)})
    assert a.stats == {"num_sims": 5, "planning_time_s": 1.5, "max_depth": 2}
    resp.action.move_viewpoint.node_id = 3
    resp.action.move_viewpoint.goal.orientation.w = 1.0
    m = action_from_pb(resp)
    assert isinstance(m, MoveViewpoint) and m.node_id == 3 and m.goal.orientation == (0, 0, 0, 1)


def test_client_rejects_bad_arguments_locally():
    with GenMOSClient("127.0.0.1:1") as c:
        with pytest.raises(ValueError, match="unknown planner parameters"):
            c.create_planner("r", num_simz=3)
        with pytest.raises(ValueError, match="planner type"):
            c.create_planner("r", type="astar")
        with pytest.raises(ValueError, match="7 numbers"):
            c.process_observation("r", [0, 0, 0])
        with pytest.raises(ValueError, match="status"):
            c.process_observation("r", [0, 0, 0, 0, 0, 0, 1], action_id="a", status="done")


def test_client_imports_no_server_packages():
    code = (
        "import sys, genmos.client.client, genmos.client.loop, genmos.client.errors, genmos.client.types\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('pomdp_py', 'open3d', 'pydantic', 'yaml')"
        " or m.startswith(('genmos.server', 'genmos.planner', 'genmos.octree', 'genmos.config'))]\n"
        "print(bad); sys.exit(1 if bad else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
