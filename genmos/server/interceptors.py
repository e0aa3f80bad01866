"""Server interceptors. :class:`RpcInterceptor` is the one place where errors become status codes.

Applies to the ``genmos.v1.GenMOS`` methods (unary and server-streaming);
health and reflection pass through untouched. In order, for every call:
a stopping server answers UNAVAILABLE; the request's ``robot_id`` must obey
the id rule (``genmos.ids``); then the inner interceptors run (auth, limits)
and the handler. One log line per RPC reads
``rpc robot=<id> method=<Name> status=<CODE> ms=<latency>`` (the id escaped
and cut, see ``genmos.ids.shown``).
"""

from __future__ import annotations

import logging
import threading
import time

import grpc

from genmos.ids import check_id, is_valid_id, shown
from genmos.server.errors import ServerStoppingError, status_and_message

log = logging.getLogger("genmos.server.rpc")
SERVICE_PREFIX = "/genmos.v1.GenMOS/"


def method_name(handler_call_details) -> str | None:
    """``PlanAction`` for ``/genmos.v1.GenMOS/PlanAction``; None for other services."""
    path = handler_call_details.method
    return path[len(SERVICE_PREFIX):] if path.startswith(SERVICE_PREFIX) else None


def robot_id_of(request) -> str | None:
    """The request's robot_id (None for requests without one: Reset)."""
    return request.robot_id if hasattr(request, "robot_id") else None


def wrap_handler(handler, unary=None, stream=None):
    """``handler`` with its unary-unary behavior passed through ``unary(behavior)`` and its
    unary-stream behavior through ``stream(behavior)`` (None = unchanged)."""
    if handler is None:
        return None
    if handler.unary_unary is not None and unary is not None:
        return grpc.unary_unary_rpc_method_handler(
            unary(handler.unary_unary),
            request_deserializer=handler.request_deserializer,
            response_serializer=handler.response_serializer,
        )
    if handler.unary_stream is not None and stream is not None:
        return grpc.unary_stream_rpc_method_handler(
            stream(handler.unary_stream),
            request_deserializer=handler.request_deserializer,
            response_serializer=handler.response_serializer,
        )
    return handler


def _finish(method: str, robot_id, t0: float, code: grpc.StatusCode) -> None:
    ms = (time.perf_counter() - t0) * 1e3
    rid = "-" if not robot_id else (robot_id if is_valid_id(robot_id) else shown(robot_id, 40))
    log.info("rpc robot=%s method=%s status=%s ms=%.1f", rid, method, code.name, ms)


def _context_code(context) -> grpc.StatusCode:
    try:
        code = context.code()
    except (AttributeError, NotImplementedError):  # grpc without ServicerContext.code()
        code = None
    if isinstance(code, grpc.StatusCode):
        return code
    return grpc.StatusCode.OK


def _admit(method: str, request, stopping: threading.Event) -> None:
    if stopping.is_set():
        raise ServerStoppingError("the server is stopping; retry once it is back")
    rid = robot_id_of(request)
    if rid is not None:
        check_id(rid, "robot_id")


class RpcInterceptor(grpc.ServerInterceptor):
    """Error mapping (``genmos.server.errors``), the stopping check, the robot_id rule and logging.

    ``stopping``: once set, new calls are UNAVAILABLE.
    """

    def __init__(self, stopping: threading.Event | None = None):
        self.stopping = stopping or threading.Event()

    def intercept_service(self, continuation, handler_call_details):
        method = method_name(handler_call_details)
        handler = continuation(handler_call_details)
        if method is None:
            return handler
        return wrap_handler(
            handler,
            unary=lambda b: self._wrap_unary(b, method),
            stream=lambda b: self._wrap_stream(b, method),
        )

    def _wrap_unary(self, behavior, method: str):
        def wrapped(request, context):
            t0 = time.perf_counter()
            code = grpc.StatusCode.OK
            log.debug("rpc start robot=%s method=%s", shown(robot_id_of(request) or "-", 40), method)
            try:
                _admit(method, request, self.stopping)
                return behavior(request, context)
            except Exception as exc:
                prior = _context_code(context)
                if prior is not grpc.StatusCode.OK:  # the handler aborted by itself
                    code = prior
                    raise
                code, message = status_and_message(exc, method)
                context.abort(code, message)
            finally:
                if code is grpc.StatusCode.OK:
                    code = _context_code(context)
                _finish(method, robot_id_of(request), t0, code)

        return wrapped

    def _wrap_stream(self, behavior, method: str):
        def wrapped(request, context):
            t0 = time.perf_counter()
            code = grpc.StatusCode.OK
            try:
                _admit(method, request, self.stopping)
                yield from behavior(request, context)
            except GeneratorExit:
                code = grpc.StatusCode.CANCELLED
                raise
            except Exception as exc:
                if _context_code(context) is not grpc.StatusCode.OK:
                    code = _context_code(context)
                    raise
                code, message = status_and_message(exc, method)
                context.abort(code, message)
            finally:
                if code is grpc.StatusCode.OK and not context.is_active():
                    code = grpc.StatusCode.CANCELLED
                _finish(method, robot_id_of(request), t0, code)

        return wrapped
