"""The one table mapping core exceptions (``genmos.errors``) to gRPC status codes.

It is applied in one place, :class:`genmos.server.interceptors.RpcInterceptor`;
servicer code just raises. Anything that is not a :class:`GenMOSError`
becomes INTERNAL with a log line on the server and no stack trace on the wire.
"""

from __future__ import annotations

import logging

import grpc

from genmos import errors as E

log = logging.getLogger("genmos.server")

# Most specific class first is not needed: lookup walks the exception's MRO.
STATUS_OF: dict[type[Exception], grpc.StatusCode] = {
    E.InvalidInputError: grpc.StatusCode.INVALID_ARGUMENT,
    E.UnknownAgentError: grpc.StatusCode.NOT_FOUND,
    E.AgentExistsError: grpc.StatusCode.ALREADY_EXISTS,
    E.PreconditionError: grpc.StatusCode.FAILED_PRECONDITION,
    E.ResourceLimitError: grpc.StatusCode.RESOURCE_EXHAUSTED,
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
        log.error("unexpected error in %s: %s: %s", method or "rpc", type(exc).__name__, exc, exc_info=exc)
        return code, INTERNAL_MESSAGE
    return code, str(exc) or type(exc).__name__
