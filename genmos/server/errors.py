"""The one table mapping exceptions to gRPC status codes, and the server's own exceptions.

It is applied in one place, :class:`genmos.server.interceptors.RpcInterceptor`;
servicer code just raises. Anything that is neither a :class:`GenMOSError` nor a
:class:`ServerError` becomes INTERNAL with a log line on the server and no stack
trace on the wire. Wire messages are one line of at most MAX_MESSAGE_CHARS.
"""

from __future__ import annotations

import logging

import grpc

from genmos import errors as E
from genmos.ids import one_line

log = logging.getLogger("genmos.server")

MAX_MESSAGE_CHARS = 1000


class ServerError(Exception):
    """An error of the serving layer (not of the core): auth, deadlines, shutdown."""


class UnauthenticatedError(ServerError):
    """No token or an unknown token."""


class PermissionDeniedError(ServerError):
    """The token may not act for this robot (or call Reset)."""


class ServerStoppingError(ServerError):
    """The server is stopping: retry against the restarted server."""


class WorkerLostError(ServerError):
    """The worker process hosting the agent died; retry (the agent is restored from its checkpoint)."""


class DeadlinePassedError(ServerError):
    """The client's deadline passed (or it cancelled) before the change was committed: nothing applied."""


# Most specific class first is not needed: lookup walks the exception's MRO.
STATUS_OF: dict[type[Exception], grpc.StatusCode] = {
    E.InvalidInputError: grpc.StatusCode.INVALID_ARGUMENT,
    E.UnknownAgentError: grpc.StatusCode.NOT_FOUND,
    E.AgentExistsError: grpc.StatusCode.ALREADY_EXISTS,
    E.PreconditionError: grpc.StatusCode.FAILED_PRECONDITION,
    E.ResourceLimitError: grpc.StatusCode.RESOURCE_EXHAUSTED,
    UnauthenticatedError: grpc.StatusCode.UNAUTHENTICATED,
    PermissionDeniedError: grpc.StatusCode.PERMISSION_DENIED,
    ServerStoppingError: grpc.StatusCode.UNAVAILABLE,
    WorkerLostError: grpc.StatusCode.UNAVAILABLE,
    DeadlinePassedError: grpc.StatusCode.DEADLINE_EXCEEDED,
}

INTERNAL_MESSAGE = "internal server error (details are in the server log)"


def status_for(exc: BaseException) -> grpc.StatusCode:
    """Status code of ``exc``: the table entry of its nearest class, else INTERNAL."""
    for cls in type(exc).__mro__:
        code = STATUS_OF.get(cls)
        if code is not None:
            return code
    return grpc.StatusCode.INTERNAL


def status_and_message(exc: BaseException, method: str = "") -> tuple[grpc.StatusCode, str]:
    """(code, message for the wire). Unexpected exceptions are logged with their traceback here."""
    code = status_for(exc)
    if code is grpc.StatusCode.INTERNAL:
        log.error("unexpected error in %s: %s: %s", method or "rpc", type(exc).__name__,
                  one_line(str(exc), 300), exc_info=exc)
        return code, INTERNAL_MESSAGE
    return code, one_line(str(exc) or type(exc).__name__, MAX_MESSAGE_CHARS)
