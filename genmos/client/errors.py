"""Client exception tree, one class per gRPC status code the server uses.

``GenMOSClientError`` <- ``RetryableError`` (UNAVAILABLE, DEADLINE_EXCEEDED:
the same call may succeed later; the SDK retries the calls that are safe to
repeat) and ``PersistentError`` (everything else: retrying the same request
gives the same answer, except RESOURCE_EXHAUSTED for a busy server, which says
so). Each carries ``code`` (``grpc.StatusCode``), ``details`` and ``method``.
"""

from __future__ import annotations

import grpc


class GenMOSClientError(Exception):
    """A failed GenMOS RPC."""

    retryable = False

    def __init__(self, code: grpc.StatusCode, details: str, method: str = ""):
        super().__init__(f"{method + ': ' if method else ''}{code.name}: {details}")
        self.code = code
        self.details = details
        self.method = method


class RetryableError(GenMOSClientError):
    """Transient: retry the call (maybe after a back-off)."""

    retryable = True


class PersistentError(GenMOSClientError):
    """Retrying the same request will fail the same way."""


class UnavailableError(RetryableError):
    """UNAVAILABLE: the server is not reachable (down, restarting, network)."""


class DeadlineExceededError(RetryableError):
    """DEADLINE_EXCEEDED: the call took longer than its deadline."""


class InvalidArgumentError(PersistentError):
    """INVALID_ARGUMENT: bad config, NaN pose, malformed cloud, unknown label ..."""


class NotFoundError(PersistentError):
    """NOT_FOUND: no agent for this robot_id."""


class AlreadyExistsError(PersistentError):
    """ALREADY_EXISTS: an agent for this robot_id exists."""


class FailedPreconditionError(PersistentError):
    """FAILED_PRECONDITION: the call is out of lifecycle order (no planner, action in flight, stale id)."""


class ResourceExhaustedError(PersistentError):
    """RESOURCE_EXHAUSTED: a server limit (message size, memory, agents, streams, concurrent calls);
    the details name the value and the limit."""


class UnauthenticatedError(PersistentError):
    """UNAUTHENTICATED: no token, or a token the server does not know."""


class PermissionDeniedError(PersistentError):
    """PERMISSION_DENIED: the token may not act for this robot_id (or call Reset)."""


class CancelledError(PersistentError):
    """CANCELLED: the call was cancelled."""


class InternalError(PersistentError):
    """INTERNAL / UNKNOWN: a server bug; the server log has the details."""


_BY_CODE: dict[grpc.StatusCode, type[GenMOSClientError]] = {
    grpc.StatusCode.UNAVAILABLE: UnavailableError,
    grpc.StatusCode.DEADLINE_EXCEEDED: DeadlineExceededError,
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgumentError,
    grpc.StatusCode.NOT_FOUND: NotFoundError,
    grpc.StatusCode.ALREADY_EXISTS: AlreadyExistsError,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPreconditionError,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhaustedError,
    grpc.StatusCode.CANCELLED: CancelledError,
    grpc.StatusCode.UNAUTHENTICATED: UnauthenticatedError,
    grpc.StatusCode.PERMISSION_DENIED: PermissionDeniedError,
    grpc.StatusCode.INTERNAL: InternalError,
    grpc.StatusCode.UNKNOWN: InternalError,
}


def from_rpc_error(err: grpc.RpcError, method: str = "") -> GenMOSClientError:
    """The client exception for a ``grpc.RpcError`` (unlisted codes become PersistentError)."""
    code = err.code() if hasattr(err, "code") else grpc.StatusCode.UNKNOWN
    details = (err.details() if hasattr(err, "details") else str(err)) or ""
    return _BY_CODE.get(code, PersistentError)(code, details, method)
