"""Server interceptor: the one place where errors become status codes, plus one log line per RPC.

Applies to the ``genmos.v1.GenMOS`` methods (unary and server-streaming);
health and reflection pass through untouched. The log line reads
``rpc robot=<id> method=<Name> status=<CODE> ms=<latency>``.
"""

from __future__ import annotations

import logging
import time

import grpc

from genmos.server.errors import status_and_message

log = logging.getLogger("genmos.server.rpc")
SERVICE_PREFIX = "/genmos.v1.GenMOS/"


def _finish(method: str, robot_id: str, t0: float, code: grpc.StatusCode) -> None:
    ms = (time.perf_counter() - t0) * 1e3
    log.info("rpc robot=%s method=%s status=%s ms=%.1f", robot_id or "-", method, code.name, ms)


def _context_code(context) -> grpc.StatusCode:
    try:
        code = context.code()
    except (AttributeError, NotImplementedError):  # grpc without ServicerContext.code()
        code = None
    if isinstance(code, grpc.StatusCode):
        return code
    return grpc.StatusCode.OK


class RpcInterceptor(grpc.ServerInterceptor):
    """Error mapping (``genmos.server.errors``) and per-RPC logging for the GenMOS service."""

    def intercept_service(self, continuation, handler_call_details):
        handler = continuation(handler_call_details)
        method_path = handler_call_details.method
        if handler is None or not method_path.startswith(SERVICE_PREFIX):
            return handler
        method = method_path[len(SERVICE_PREFIX):]
        if handler.unary_unary is not None:
            return grpc.unary_unary_rpc_method_handler(
                _wrap_unary(handler.unary_unary, method),
                request_deserializer=handler.request_deserializer,
                response_serializer=handler.response_serializer,
            )
        if handler.unary_stream is not None:
            return grpc.unary_stream_rpc_method_handler(
                _wrap_stream(handler.unary_stream, method),
                request_deserializer=handler.request_deserializer,
                response_serializer=handler.response_serializer,
            )
        return handler


def _wrap_unary(behavior, method: str):
    def wrapped(request, context):
        t0 = time.perf_counter()
        code = grpc.StatusCode.OK
        try:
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
            _finish(method, getattr(request, "robot_id", ""), t0, code)

    return wrapped


def _wrap_stream(behavior, method: str):
    def wrapped(request, context):
        t0 = time.perf_counter()
        robot_id = getattr(request, "robot_id", "")
        code = grpc.StatusCode.OK
        try:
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
            _finish(method, robot_id, t0, code)

    return wrapped
