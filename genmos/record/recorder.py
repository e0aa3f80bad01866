"""The server's recorder: one Rerun recording per agent, written by one background thread.

The servicer calls the hooks (``region``, ``observation``, ``plan``,
``close_agent``, ``close_agents``) after a call succeeded, holding the
agent's lock. A hook only copies what it needs from the agent (the dense
ground-level beliefs, the occupancy grid when it changed, the graph when it
was resampled; the planned action and its stats in ``plan``, which copies
nothing but the graph) and queues a job; the writer thread turns the copies
into Rerun archetypes and logs them (``genmos.record.agent_log`` lists the
entities). The servicer runs each PlanAction's planning inside
:meth:`Recorder.planning`; the writer holds off while any plan runs (it checks
before each archetype it builds), so it does not compete with the planner for
the interpreter. The queue is bounded (``queue_size`` jobs and
``max_pending_bytes`` of copies, 256 MiB): a hook waits only when the writer
is that far behind. :data:`NULL_RECORDER` has the same hooks and does
nothing (the server's default: recording off costs a method call).

A recording is opened when a hook first sees an agent and closed (flushed,
file complete) when the agent is deleted, on Reset, or by :meth:`Recorder.close`.
Files are ``DIR/<robot_id>.rrd`` (``<robot_id>-2.rrd`` ... when the name is taken).
A job or hook that raises is logged and counted in ``errors``; the search goes on.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import re
import threading
import time
import uuid
import weakref
from collections.abc import Callable
from pathlib import Path

import numpy as np

from genmos.record.agent_log import AgentLog, CameraSpec

log = logging.getLogger("genmos.record")

DEFAULT_VIEW_URL = "rerun+http://127.0.0.1:9876/proxy"


_NO_CONTEXT = contextlib.nullcontext()


class NullRecorder:
    """Recording off: every hook is a no-op."""

    enabled = False
    paths: tuple = ()

    def planning(self):
        return _NO_CONTEXT

    def region(self, entry, cloud, created: bool) -> None:
        pass

    def observation(self, entry, pose7, detections, objects_found, planned) -> None:
        pass

    def plan(self, entry, planned, rpc_s: float) -> None:
        pass

    def close_agent(self, robot_id: str) -> None:
        pass

    def close_agents(self) -> None:
        pass

    def close(self) -> None:
        pass


NULL_RECORDER = NullRecorder()


def _safe(hook):
    """A hook never fails the RPC that called it: a problem is logged and counted."""

    def wrapped(self, *args, **kwargs):
        try:
            return hook(self, *args, **kwargs)
        except Exception as e:  # noqa: BLE001
            self.errors += 1
            log.warning("recording hook %s failed: %s: %s", hook.__name__, type(e).__name__, e)

    wrapped.__name__, wrapped.__doc__ = hook.__name__, hook.__doc__
    return wrapped


def _file_stem(robot_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", robot_id) or "agent"


class Recorder:
    """Records every agent of a server (see the module doc).

    ``directory``: where the ``.rrd`` files go (None: no files). ``view_url``: a Rerun
    viewer's gRPC URL to stream to as well (None: no streaming); at least one is needed.
    ``top_k``: belief cells logged per object and step. ``max_points``: point-cloud points
    logged per UpdateSearchRegion. Raises ImportError when ``rerun-sdk`` is missing.
    """

    enabled = True

    def __init__(self, directory: str | Path | None = None, view_url: str | None = None, top_k: int = 1000,
                 max_points: int = 20_000, queue_size: int = 256, max_pending_bytes: int = 256 * 2**20):
        import rerun  # noqa: F401 - fail here, at start-up, when the package is missing

        if directory is None and view_url is None:
            raise ValueError("Recorder needs a directory, a view_url or both")
        self.directory = None if directory is None else Path(directory)
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
        self.view_url = view_url
        self.top_k = int(top_k)
        self.max_points = int(max_points)
        self.max_pending_bytes = int(max_pending_bytes)
        self._pending_bytes = 0
        self._room = threading.Condition()
        self.errors = 0
        self.paths: list[Path] = []  # every recording file opened, in order
        self._logs: dict[str, tuple[weakref.ref, AgentLog]] = {}
        self._lock = threading.Lock()
        self._q: queue.Queue = queue.Queue(maxsize=queue_size)
        self._closed = False
        self._plans = 0  # PlanActions planning right now
        self._plans_lock = threading.Lock()
        self._idle = threading.Event()  # set when no plan runs
        self._idle.set()
        self._thread = threading.Thread(target=self._work, name="genmos-recorder", daemon=True)
        self._thread.start()

    # --- writer thread -------------------------------------------------------------
    def _work(self) -> None:
        while True:
            job = self._q.get()
            if job is None:
                return
            fn, args, nbytes = job
            try:
                fn(*args)
            except Exception as e:  # noqa: BLE001 - a recording problem must not stop the search
                self.errors += 1
                log.warning("recording job %s failed: %s: %s", getattr(fn, "__name__", fn), type(e).__name__, e)
            finally:
                if nbytes:
                    with self._room:
                        self._pending_bytes -= nbytes
                        self._room.notify_all()

    @contextlib.contextmanager
    def planning(self):
        """Around a PlanAction (its planning and reply): the writer thread waits until it ends."""
        with self._plans_lock:
            self._plans += 1
            self._idle.clear()
        try:
            yield
        finally:
            with self._plans_lock:
                self._plans -= 1
                if self._plans == 0:
                    self._idle.set()

    def _gate(self) -> None:
        self._idle.wait()

    def _submit(self, fn: Callable, *args, nbytes: int = 0) -> None:
        """Queue a job; waits while the queue is full or its copies exceed ``max_pending_bytes``."""
        if nbytes:
            with self._room:
                while self._pending_bytes and self._pending_bytes + nbytes > self.max_pending_bytes:
                    self._room.wait()
                self._pending_bytes += nbytes
        self._q.put((fn, args, nbytes))

    def flush(self) -> None:
        """Wait until every job queued so far is written."""
        done = threading.Event()
        self._submit(done.set)
        done.wait()

    # --- per-agent recordings --------------------------------------------------------
    def _new_path(self, robot_id: str) -> Path | None:
        if self.directory is None:
            return None
        stem = _file_stem(robot_id)
        path, n = self.directory / f"{stem}.rrd", 1
        while path.exists() or path in self.paths:
            n += 1
            path = self.directory / f"{stem}-{n}.rrd"
        return path

    def _log_for(self, entry) -> AgentLog:
        """The open recording of ``entry`` (a new one for a new agent of a reused robot id)."""
        with self._lock:
            held = self._logs.get(entry.robot_id)
            if held is not None and held[0]() is entry:
                return held[1]
            if held is not None:
                self._submit(held[1].close)
            alog = AgentLog(entry.robot_id, self._new_path(entry.robot_id), self.view_url, self.top_k,
                            self.max_points, gate=self._gate)
            if alog.path is not None:
                self.paths.append(alog.path)
            self._logs[entry.robot_id] = (weakref.ref(entry), alog)
            self._submit(alog.open, f"{entry.robot_id}-{uuid.uuid4().hex[:12]}")
            return alog

    def log_for_robot(self, robot_id: str) -> AgentLog | None:
        """The open recording of ``robot_id``'s agent, if any."""
        with self._lock:
            held = self._logs.get(robot_id)
        return None if held is None else held[1]

    def close_agent(self, robot_id: str) -> None:
        with self._lock:
            held = self._logs.pop(robot_id, None)
        if held is not None:
            self._submit(held[1].close)

    def close_agents(self) -> None:
        with self._lock:
            held = list(self._logs.values())
            self._logs.clear()
        for _, alog in held:
            self._submit(alog.close)

    def close(self) -> None:
        """Close every recording, write out the queue, stop the writer thread (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.close_agents()
        self._q.put(None)
        with self._plans_lock:  # a plan still running must not hold the last writes back
            self._idle.set()
        self._thread.join()

    # --- hooks (RPC threads, agent lock held) ---------------------------------------------
    @_safe
    def region(self, entry, cloud, created: bool) -> None:
        """After UpdateSearchRegion: the region (new agent), the cloud, the occupancy if it changed."""
        agent = entry.agent
        alog = self._log_for(entry)
        region = camera = None
        if created:
            region = agent.region
            det = agent.config.detector(agent.object_ids[0])
            camera = CameraSpec(det.fov_deg, det.aspect, det.far)
        occ = agent.occupancy
        occupied = None
        if occ.version != alog.occupancy_version:
            alog.occupancy_version = occ.version
            occupied = occ.occupied.copy()
        self._submit(alog.write_region, alog.step, time.time(), region, camera, occupied, cloud,
                     nbytes=(0 if occupied is None else occupied.nbytes) + (0 if cloud is None else cloud.nbytes))

    @_safe
    def observation(self, entry, pose7, detections, objects_found, planned) -> None:
        """After ProcessObservation: camera, detections, beliefs, what was found (and the Find's outcome)."""
        from genmos.planner.agent import PlannedFind

        agent = entry.agent
        alog = self._log_for(entry)
        beliefs = {oid: np.array(agent.beliefs[oid].values(0)) for oid in agent.object_ids}
        now_found = set(agent.found)
        newly = {}
        for oid in agent.found:
            if oid in alog.found:
                continue
            if isinstance(planned, PlannedFind) and oid in planned.locations_world:
                newly[oid] = np.asarray(planned.locations_world[oid], dtype=np.float64).copy()
            else:  # confirmed without a planned Find: mark the belief's most probable cell
                keys, _ = agent.beliefs[oid].top_k(1)
                newly[oid] = agent.region.grid_to_world(keys)[0]
        alog.found = now_found
        find = None
        if isinstance(planned, PlannedFind):
            find = (list(planned.object_ids), [i for i in planned.object_ids if i in set(objects_found)])
        self._submit(alog.write_observation, alog.step, time.time(), np.array(pose7, dtype=np.float64),
                     list(detections), beliefs, newly, find, nbytes=sum(v.nbytes for v in beliefs.values()))

    @_safe
    def plan(self, entry, planned, rpc_s: float) -> None:
        """After PlanAction: the step advances; the action, the planner's stats, the graph if resampled."""
        from genmos.planner.agent import PlannedFind

        agent = entry.agent
        alog = self._log_for(entry)
        alog.step += 1
        graph = None
        if agent.graph is not alog.graph_key:
            alog.graph_key = agent.graph
            graph = (agent.graph.positions_world.copy(), np.asarray(agent.graph.edges).copy())
        stats = dict(getattr(planned, "stats", {}) or {})
        if isinstance(planned, PlannedFind):
            self._submit(alog.write_plan, alog.step, time.time(), "find", None,
                         {k: np.asarray(v).copy() for k, v in planned.locations_world.items()}, stats, rpc_s, graph)
        else:
            self._submit(alog.write_plan, alog.step, time.time(), "move", np.asarray(planned.camera_pose7).copy(),
                         None, stats, rpc_s, graph)

    # --- simulated searches ---------------------------------------------------------------
    @_safe
    def truth(self, entry, objects: dict, obstacles=None) -> None:
        """Log a simulated search's ground truth (static, ``truth/...``) into ``entry``'s recording."""
        alog = self._log_for(entry)
        self._submit(alog.write_truth, {k: (np.asarray(c, float).copy(), np.asarray(s, float).copy())
                                        for k, (c, s) in objects.items()}, obstacles)
