"""Server assembly: :func:`create_server` (tests bind port 0) apart from :func:`serve` (signals, blocking).

The server hosts ``genmos.v1.GenMOS``, the standard ``grpc.health.v1``
service (NOT_SERVING until :meth:`GenMOSServer.set_serving`, which
:func:`create_server` calls after warming up unless ``ready=False``) and
server reflection. The message size limit applies to both directions; a
larger request is answered RESOURCE_EXHAUSTED by gRPC itself.
"""

from __future__ import annotations

import logging
import signal
import threading
from concurrent import futures
from dataclasses import dataclass

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from genmos.proto.v1 import genmos_service_pb2, genmos_service_pb2_grpc
from genmos.server.interceptors import RpcInterceptor
from genmos.server.registry import AgentRegistry
from genmos.server.servicer import GenMOSServicer

log = logging.getLogger("genmos.server")

SERVICE_NAME = genmos_service_pb2.DESCRIPTOR.services_by_name["GenMOS"].full_name  # "genmos.v1.GenMOS"
DEFAULT_MAX_MESSAGE_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True)
class ServerSettings:
    """Server settings (``genmos serve`` flags)."""

    host: str = "127.0.0.1"  # loopback by default; "0.0.0.0" to serve the network
    port: int = 50051  # 0 = any free port (tests)
    max_workers: int = 16  # RPC worker threads
    max_listen_streams: int | None = None  # open ListenServer streams; default max_workers // 2, at most max_workers - 1
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES  # send and receive limit
    listen_poll_s: float = 0.5  # bound on one ListenServer wait before re-checking the client
    grace_s: float = 5.0  # graceful stop: in-flight RPCs get this long
    record_dir: str | None = None  # write one Rerun recording per agent here (genmos.record)
    view_url: str | None = None  # stream the recordings to the Rerun viewer at this gRPC URL

    def listen_limit(self) -> int:
        """Cap on open ListenServer streams: never every worker, so unary RPCs always get a thread."""
        wanted = self.max_workers // 2 if self.max_listen_streams is None else self.max_listen_streams
        return max(1, min(wanted, self.max_workers - 1))


class GenMOSServer:
    """A started gRPC server with its servicer, registry and health servicer."""

    def __init__(self, grpc_server: grpc.Server, servicer: GenMOSServicer, health_servicer, settings):
        self.grpc_server = grpc_server
        self.servicer = servicer
        self.registry = servicer.registry
        self.health = health_servicer
        self.settings = settings
        self.recorder = servicer.recorder  # genmos.record: NULL_RECORDER when recording is off

    def set_serving(self, serving: bool = True) -> None:
        status = health_pb2.HealthCheckResponse.SERVING if serving else health_pb2.HealthCheckResponse.NOT_SERVING
        for name in ("", SERVICE_NAME):
            self.health.set(name, status)

    def stop(self, grace: float | None = None) -> None:
        """Health NOT_SERVING, end ListenServer streams, then stop (in-flight RPCs get ``grace`` s);
        then close the recordings."""
        self.health.enter_graceful_shutdown()
        self.registry.reset()
        self.grpc_server.stop(self.settings.grace_s if grace is None else grace).wait()
        self.recorder.close()

    def wait_for_termination(self, timeout: float | None = None) -> bool:
        return self.grpc_server.wait_for_termination(timeout)


_WARM = False
_WARM_YAML = """
objects: [{id: warm}]
search_region: {octree_size: 8, res: 0.25, region_size: [2.0, 2.0, 2.0], center: [0.0, 0.0, 1.0]}
view_graph: {num_nodes: 2, num_candidates: 20}
planner: {num_sims: 5, max_depth: 2}
"""


def warm_up() -> bool:
    """Import the core and run one tiny agent (build, observe, plan) so the first real RPCs
    do not pay for lazy imports and first-call set-up (~1 s of open3d/pomdp-py start-up).

    Returns False when the core cannot be imported (the server then stays NOT_SERVING).
    Done once per process.
    """
    global _WARM
    if _WARM:
        return True
    try:
        import numpy as np

        from genmos.config import load_agent_config
        from genmos.planner.agent import SearchAgent
    except ImportError as e:
        log.error("core agent not importable (%s): staying NOT_SERVING", e)
        return False
    try:
        cfg = load_agent_config(_WARM_YAML)
        rng = np.random.default_rng(0)
        cloud = (rng.uniform(-1.0, 1.0, size=(200, 3)) * [1.0, 1.0, 0.02] + [0.0, 0.0, 0.1]).astype(np.float32)
        agent = SearchAgent(cfg, cloud, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]))
        agent.update(np.array([-0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]), [])
        agent.set_planner(cfg.planner)
        agent.plan()
    except Exception as e:  # noqa: BLE001 - a warm-up problem must not keep the server down
        log.warning("warm-up run failed (%s: %s); serving anyway", type(e).__name__, e)
    _WARM = True
    return True


def create_server(settings: ServerSettings | None = None, ready: bool = True) -> tuple[GenMOSServer, int]:
    """Build, bind and start the server; return it and the bound port.

    Health reports NOT_SERVING until the server is ready: after :func:`warm_up`
    succeeds when ``ready``; with ``ready=False`` the caller calls ``server.set_serving()``.
    """
    settings = settings or ServerSettings()
    limit = int(settings.max_message_bytes)
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=settings.max_workers, thread_name_prefix="genmos-rpc"),
        interceptors=[RpcInterceptor()],
        options=[
            ("grpc.max_receive_message_length", limit),
            ("grpc.max_send_message_length", limit),
            ("grpc.so_reuseport", 0),
        ],
    )
    recorder = None
    if settings.record_dir is not None or settings.view_url is not None:
        from genmos.record.recorder import Recorder

        recorder = Recorder(settings.record_dir, settings.view_url)
        log.info("recording every agent%s%s", f" into {settings.record_dir}" if settings.record_dir else "",
                 f", streaming to {settings.view_url}" if settings.view_url else "")
    servicer = GenMOSServicer(
        AgentRegistry(max_listen_streams=settings.listen_limit()), listen_poll_s=settings.listen_poll_s,
        recorder=recorder,
    )
    genmos_service_pb2_grpc.add_GenMOSServicer_to_server(servicer, server)
    health_servicer = health.HealthServicer(
        experimental_non_blocking=True,
        experimental_thread_pool=futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="genmos-health"),
    )
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    reflection.enable_server_reflection((SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME), server)
    port = server.add_insecure_port(f"{settings.host}:{settings.port}")
    if port == 0:
        raise OSError(f"could not bind {settings.host}:{settings.port}")
    wrapper = GenMOSServer(server, servicer, health_servicer, settings)
    wrapper.set_serving(False)
    server.start()
    if ready and warm_up():
        wrapper.set_serving(True)
    log.info("GenMOS server listening on %s:%d", settings.host, port)
    return wrapper, port


def serve(settings: ServerSettings | None = None) -> int:
    """Run until SIGINT/SIGTERM, then stop gracefully. Returns the exit code (0)."""
    server, _ = create_server(settings)
    stop = threading.Event()

    def _on_signal(signum, _frame):
        log.info("signal %s: stopping", signal.Signals(signum).name)
        stop.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not stop.wait(0.5):
            pass
    finally:
        server.stop()
        for s, h in previous.items():
            signal.signal(s, h)
    log.info("GenMOS server stopped")
    return 0
