"""``SearchLoop``: the generic robot search loop, written once for every robot.

create agent -> region cloud -> planner -> first observation, then repeat
plan -> robot executes (``move_to`` / ``signal_find``) -> ``observe`` ->
ProcessObservation (the action id and its status, the ids ``signal_find``
confirmed; a cloud in the observation is sent with UpdateSearchRegion first)
until every target is found, the step or time budget runs out, or the robot
fails (then the action is reported aborted, ``robot.stop()`` is called and
the loop ends cleanly). A move the robot declines (``move_to`` returns False)
is reported aborted with what the robot observes where it stopped. ``robot.stop()`` is called whenever the loop ends;
the agent is deleted unless ``keep_agent``. Server errors propagate as
:mod:`genmos.client.errors` exceptions after the same clean-up. The server's
warnings are recorded per step; a warning saying the search cannot move
(:data:`BLOCKING_WARNINGS`) that repeats ``stuck_after`` plans in a row ends
the loop with reason "stuck".

Resuming: when a call fails UNAVAILABLE (the server restarted, e.g. after a crash,
with ``--state-dir``), the loop polls GetRobotBelief with doubling waits (0.1 s up
to 2 s) for at most ``reconnect_timeout_s`` and continues from the state the
server reports: a lost UpdateSearchRegion / ProcessObservation is sent again with
its original ``request_id`` (the server applies it once, or answers the stored
reply); a PlanAction whose reply was lost while the server kept its action in
flight has that action reported aborted (the robot looks again) and is planned
again. A server that comes back without the agent ends the loop NOT_FOUND.

With ``record`` (a ``.rrd`` path) the loop records the robot's own camera
images, when the robot gives them (an optional ``camera_images()`` method,
see :mod:`genmos.client.robot`), after every observation, on the same
``step`` timeline as the server's recording (``genmos.record``): entity
``robot/camera/<name>``, an image (H x W x 3 uint8) or a depth image
(H x W float32, metres). This needs ``rerun-sdk``, imported only then.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

from genmos.client.client import GenMOSClient
from genmos.client.errors import (
    AlreadyExistsError,
    DeadlineExceededError,
    FailedPreconditionError,
    NotFoundError,
    UnavailableError,
)
from genmos.client.robot import Robot
from genmos.client.types import Action, Find, MoveViewpoint, Observation

log = logging.getLogger("genmos.client.loop")

# warning codes that say the search cannot move (see docs/robot-adapter.md)
BLOCKING_WARNINGS = ("no_view_positions", "all_nodes_unreachable")


@dataclass(frozen=True)
class StepRecord:
    """One loop step: the planned ``action``, whether the robot executed it (``ok``), the ids
    confirmed by it, and the seconds spent in PlanAction (``plan_s``) and in
    UpdateSearchRegion + ProcessObservation (``update_s``), and the server's ``warnings``
    ("<code>: <message>") of PlanAction, UpdateSearchRegion and ProcessObservation in that step."""

    step: int
    action: Action
    ok: bool
    confirmed: tuple[str, ...]
    plan_s: float
    update_s: float
    warnings: tuple[str, ...] = ()  # the server's warnings of this step's RPCs, in call order


@dataclass(frozen=True)
class SearchResult:
    """Outcome of one search. ``reason``: "all_found" | "time_budget" | "max_steps" | "robot_failed"
    | "stuck" (the same blocking warning, :data:`BLOCKING_WARNINGS`, came back ``stuck_after``
    PlanActions in a row; ``detail`` holds it). ``warnings``: those of the set-up calls (first
    region and observation), before any step.

    ``false_finds`` counts, over every Find, the declared ids the robot did not confirm.
    ``elapsed_s`` is the loop's clock at the end (wall time by default).
    """

    success: bool
    found: tuple[str, ...]
    false_finds: int
    steps: int
    planning_time_s: float
    update_time_s: float
    elapsed_s: float
    reason: str
    history: list[StepRecord] = field(default_factory=list)
    detail: str = ""
    warnings: tuple[str, ...] = ()


class _RobotFailed(Exception):
    pass


class SearchLoop:
    """Drive ``robot`` with the agent ``robot_id`` on the server behind ``client``.

    ``config_yaml``: agent config text. ``planner``: dict of CreatePlanner overrides
    (``type`` and planner keys; None = the config's planner). ``max_steps``: planned
    actions at most. ``time_budget_s``: stop planning once ``clock()`` reaches it.
    ``clock``: callable returning elapsed system seconds (default: wall time since
    ``run()`` began). ``on_step(record)`` is called after each step.
    ``retry_failed_moves``: failed moves tolerated (reported aborted, then replanned)
    before the robot counts as failed. ``listen``: follow the agent's ListenServer stream
    and, when the server asks for it, send ``robot.region_cloud()`` again before the next
    PlanAction; a stream the server refuses (RESOURCE_EXHAUSTED, PERMISSION_DENIED ...) or
    ends with an error raises that ``GenMOSClientError`` from ``run()`` (after the usual
    clean-up), at once or before the next PlanAction. ``stuck_after``: stop (reason "stuck")
    once PlanAction returned a warning with the same blocking code (:data:`BLOCKING_WARNINGS`)
    this many times in a row (0: never). ``record``: a ``.rrd`` file for the
    robot's camera images (module doc). Live attributes while running:
    ``planning_time_s``, ``update_time_s``, ``steps``. ``reconnect_timeout_s``: how long
    the loop waits for an UNAVAILABLE server to come back before raising (0 = at once; see
    the module doc); ``reconnects`` counts the resumes. ``timer``: the clock that times each
    RPC into ``planning_time_s`` / ``update_time_s`` (default ``time.perf_counter``, wall
    time; a simulation whose server runs in the same process may pass ``time.process_time``
    to count the CPU seconds the calls used, whatever else the machine is doing).
    """

    def __init__(
        self,
        client: GenMOSClient,
        robot: Robot,
        robot_id: str,
        config_yaml: str,
        planner: dict | None = None,
        max_steps: int = 100,
        time_budget_s: float | None = None,
        clock: Callable[[], float] | None = None,
        on_step: Callable[[StepRecord], None] | None = None,
        keep_agent: bool = False,
        retry_failed_moves: int = 0,
        listen: bool = False,
        stuck_after: int = 3,
        record: str | None = None,
        reconnect_timeout_s: float = 30.0,
        timer: Callable[[], float] = time.perf_counter,
    ):
        self.client = client
        self.robot = robot
        self.robot_id = robot_id
        self.config_yaml = config_yaml
        self.planner = dict(planner or {})
        self.max_steps = max_steps
        self.time_budget_s = time_budget_s
        self.clock = clock
        self.on_step = on_step
        self.keep_agent = keep_agent
        self.retry_failed_moves = retry_failed_moves
        self.listen = listen
        self.stuck_after = stuck_after
        self._warnings: list[str] = []  # warnings since the last step record
        self.reconnect_timeout_s = float(reconnect_timeout_s)
        self.timer = timer
        self.reconnects = 0
        self._listening = None
        self.record = record
        self._rec = None  # rerun RecordingStream of the camera images, while running with ``record``
        self.region_requested = threading.Event()
        self.listen_error: Exception | None = None
        self.region_updates = 0
        self.planning_time_s = 0.0
        self.update_time_s = 0.0
        self.steps = 0
        self.history: list[StepRecord] = []
        self._last_pose = None  # last camera pose the robot gave (fallback for an aborted report)

    # --- timed RPCs --------------------------------------------------------------------
    def _timed_update(self, fn, *args, **kwargs):
        t0 = self.timer()
        try:
            res = fn(*args, **kwargs)
        finally:
            self.update_time_s += self.timer() - t0
        self._warnings.extend(getattr(res, "warnings", ()))
        return res

    @staticmethod
    def _robot_call(fn, *args):
        """Call a robot method; any exception it raises becomes _RobotFailed."""
        try:
            return fn(*args)
        except Exception as e:  # any robot-side exception is a robot failure
            raise _RobotFailed(f"{getattr(fn, '__name__', 'robot')}: {type(e).__name__}: {e}") from e

    def _send_observation(self, obs: Observation, objects_found=(), action_id=None, status="finished"):
        if self._rec is not None:
            self._record_images()
        pose = self._robot_call(self.robot.camera_pose)
        self._last_pose = pose
        if obs.cloud is not None and len(obs.cloud):
            self._timed_update(self._resumable, self.client.update_search_region, self.robot_id, obs.cloud, pose,
                               request_id=uuid.uuid4().hex)
        return self._timed_update(
            self._resumable, self.client.process_observation, self.robot_id, pose, obs.detections,
            objects_found=objects_found, action_id=action_id, status=status, request_id=uuid.uuid4().hex,
        )

    def _report_aborted(self, action_id: str, observe: bool = False) -> bool:
        """Close ``action_id`` as aborted with an observation taken wherever the robot stopped.

        With ``observe`` (the robot works, only the action failed) the robot looks first, so the
        server is not told "nothing detected" about a view nobody looked at; without it, or if
        that fails, no detections are sent. If the robot cannot give its pose, the last pose it
        gave is used, so the action is still closed. Returns False if a robot call failed.
        """
        healthy = True
        detections: tuple = ()
        if observe:
            try:
                detections = tuple(self.robot.observe().detections)
            except Exception as e:  # noqa: BLE001 - a robot failure: report without detections
                log.warning("robot %s could not observe after the failed action: %s", self.robot_id, e)
                healthy = False
        try:
            pose = self.robot.camera_pose()
            self._last_pose = pose
        except Exception as e:  # noqa: BLE001 - fall back to the last pose the robot reported
            log.warning("robot %s has no camera pose (%s); using its last one", self.robot_id, e)
            pose, healthy = self._last_pose, False
        if pose is None:
            log.warning("could not report action %s aborted: the robot never gave a pose", action_id)
            return False
        try:
            self._timed_update(
                self._resumable, self.client.process_observation, self.robot_id, pose, detections,
                action_id=action_id, status="aborted", request_id=uuid.uuid4().hex,
            )
        except Exception as e:  # noqa: BLE001 - the robot already failed; the loop ends anyway
            log.warning("could not report action %s aborted: %s", action_id, e)
        return healthy

    # --- server requests (ListenServer) ---------------------------------------------------
    def _start_listening(self):
        stream = self.client.listen_server(self.robot_id)
        events = iter(stream)
        next(events)  # the server's first STATUS event, or its refusal (raised here)

        def consume():
            try:
                for ev in events:
                    if ev.type == "request_update_search_region":
                        self.region_requested.set()
            except Exception as e:  # noqa: BLE001 - handed to the loop, which raises it
                self.listen_error = e

        thread = threading.Thread(target=consume, name=f"listen-{self.robot_id}", daemon=True)
        thread.start()
        return stream, thread

    def _send_region(self) -> None:
        cloud = self._robot_call(self.robot.region_cloud)
        pose = self._robot_call(self.robot.camera_pose)
        self._last_pose = pose
        self._timed_update(self._resumable, self.client.update_search_region, self.robot_id, cloud, pose,
                           request_id=uuid.uuid4().hex)
        self.region_updates += 1

    # --- resuming after UNAVAILABLE --------------------------------------------------------
    def _resumable(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)``; on UNAVAILABLE wait for the server and call it again (same request id)."""
        since = None
        while True:
            try:
                return fn(*args, **kwargs)
            except UnavailableError as e:
                since = since or time.monotonic()
                self._await_server(e, since)

    def _await_server(self, error: UnavailableError, since: float, missing_ok: bool = False):
        """Poll GetRobotBelief until the server answers (bounded, doubling waits); then follow its
        stream again. Returns the RobotBelief (None: the agent has no region yet); raises ``error``
        when the server stays away ``reconnect_timeout_s`` after ``since`` (the call's first failure),
        NotFoundError when it came back without the agent."""
        deadline = since + self.reconnect_timeout_s
        if time.monotonic() >= deadline:
            raise error
        delay = 0.1
        log.warning("server unavailable (%s); waiting up to %.0f s to resume %s", error, self.reconnect_timeout_s,
                    self.robot_id)
        while True:
            try:
                rb = self.client.get_robot_belief(self.robot_id)
                break
            except FailedPreconditionError:
                rb = None
                break
            except NotFoundError:
                if not missing_ok:
                    raise
                rb = None
                break
            except (UnavailableError, DeadlineExceededError):
                if time.monotonic() + delay > deadline:
                    raise error from None
                time.sleep(delay)
                delay = min(2.0 * delay, 2.0)
        self.reconnects += 1
        log.info("resuming %s: server state %s", self.robot_id, "created" if rb is None else rb.state)
        if self._listening is not None:
            self._listening[0].cancel()
            self._listening[1].join(5.0)
            self.listen_error = None
            self._listening = self._start_listening()
        return rb

    def _create_agent(self) -> set[str]:
        since = None
        while True:
            try:
                return set(self.client.create_agent(self.robot_id, self.config_yaml))
            except UnavailableError as e:
                since = since or time.monotonic()
                self._await_server(e, since, missing_ok=True)
            except AlreadyExistsError:
                if not self.reconnects:
                    raise
                # created by the call whose reply was lost: nothing happened to it yet, so start it afresh
                self.client.delete_agent(self.robot_id)

    def _plan(self) -> Action:
        """PlanAction; after a resume, an action the server planned but never delivered is closed first."""
        since = None
        while True:
            try:
                return self.client.plan_action(self.robot_id)
            except UnavailableError as e:
                since = since or time.monotonic()
                rb = self._await_server(e, since)
                if rb is not None and rb.action_in_flight:
                    self._report_aborted(rb.action_in_flight, observe=True)

    # --- the loop ------------------------------------------------------------------------
    def run(self) -> SearchResult:
        t_start = time.perf_counter()
        clock = self.clock or (lambda: time.perf_counter() - t_start)
        targets = self._create_agent()
        found: set[str] = set()
        false_finds = 0
        reason = "max_steps"
        detail = ""
        setup_warnings: tuple[str, ...] = ()
        stuck_code, stuck_count = "", 0
        failed_moves = 0
        in_flight = None
        try:
            self._send_region()
            if self.listen:
                self._listening = self._start_listening()
            self._resumable(self.client.create_planner, self.robot_id, **self.planner)
            if self.record is not None:
                self._open_recording()
            found |= set(self._send_observation(self._robot_call(self.robot.observe)).found)
            setup_warnings, self._warnings = tuple(self._warnings), []
            while True:
                if targets <= found:
                    reason = "all_found"
                    break
                if self.steps >= self.max_steps:
                    reason = "max_steps"
                    break
                if self.time_budget_s is not None and clock() >= self.time_budget_s:
                    reason = "time_budget"
                    break
                if self.listen_error is not None:
                    if not isinstance(self.listen_error, UnavailableError):
                        raise self.listen_error
                    self._await_server(self.listen_error, time.monotonic())
                if self.region_requested.is_set():
                    self.region_requested.clear()
                    self._send_region()
                t0 = self.timer()
                action = self._plan()
                plan_s = self.timer() - t0
                self.planning_time_s += plan_s
                self.steps += 1
                self._warnings[:0] = action.warnings
                blocking = [w for w in action.warnings if w.split(":", 1)[0] in BLOCKING_WARNINGS]
                code = blocking[0].split(":", 1)[0] if blocking else ""
                stuck_count = stuck_count + 1 if code and code == stuck_code else (1 if code else 0)
                stuck_code = code
                in_flight = action.action_id
                u0 = self.update_time_s
                raised = False
                try:
                    ok, confirmed, obs = self._execute(action)
                except _RobotFailed as e:
                    log.warning("robot %s failed on step %d: %s", self.robot_id, self.steps, e)
                    ok, confirmed, obs, raised = False, (), None, True
                if not ok:
                    in_flight = None
                    # a move the robot declined: it still works, so it looks where it stopped
                    healthy = self._report_aborted(action.action_id, observe=not raised)
                    self._record(action, False, (), plan_s, self.update_time_s - u0)
                    failed_moves += 1
                    if not healthy or failed_moves > self.retry_failed_moves:
                        reason = "robot_failed"
                        break
                    continue
                res = self._send_observation(obs, objects_found=confirmed, action_id=action.action_id)
                in_flight = None
                found |= set(res.found) & targets
                if isinstance(action, Find):
                    false_finds += len(set(action.object_ids) - set(confirmed))
                self._record(action, True, confirmed, plan_s, self.update_time_s - u0)
                if self.stuck_after and stuck_count >= self.stuck_after and not targets <= found:
                    reason, detail = "stuck", blocking[0]
                    log.warning("search of %s stopped: %s", self.robot_id, detail)
                    break
        except _RobotFailed as e:  # the robot failed outside an action (region, pose, observe)
            log.warning("robot %s failed: %s", self.robot_id, e)
            reason = "robot_failed"
            if in_flight is not None:
                self._report_aborted(in_flight)
        finally:
            if self._listening is not None:
                self._listening[0].cancel()
                self._listening[1].join(5.0)
                self._listening = None
            self._stop_robot()
            self._close_recording()
            if not self.keep_agent:
                try:
                    self.client.delete_agent(self.robot_id)
                except Exception as e:  # noqa: BLE001
                    log.warning("could not delete agent %s: %s", self.robot_id, e)
        return SearchResult(
            success=targets <= found,
            found=tuple(sorted(found)),
            false_finds=false_finds,
            steps=self.steps,
            planning_time_s=self.planning_time_s,
            update_time_s=self.update_time_s,
            elapsed_s=float(clock()),
            reason=reason,
            history=list(self.history),
            detail=detail,
            warnings=setup_warnings,
        )

    def _execute(self, action: Action) -> tuple[bool, tuple[str, ...], Observation | None]:
        """Run ``action`` on the robot and observe; robot exceptions become _RobotFailed."""
        if isinstance(action, MoveViewpoint):
            if not self._robot_call(self.robot.move_to, action):
                return False, (), None
            confirmed: tuple[str, ...] = ()
        else:
            confirmed = tuple(self._robot_call(self.robot.signal_find, action))
        return True, confirmed, self._robot_call(self.robot.observe)

    # --- camera-image recording ----------------------------------------------------------
    def _open_recording(self) -> None:
        import rerun as rr

        self._rec = rr.RecordingStream("genmos", recording_id=f"{self.robot_id}-camera-{time.time_ns()}")
        self._rec.set_sinks(rr.FileSink(str(self.record)))
        self._rec.send_recording_name(f"GenMOS robot camera: {self.robot_id}")

    def _record_images(self) -> None:
        """Log ``robot.camera_images()`` at the current step; a robot without it logs nothing.
        A failing or malformed image is logged as a warning, never a robot failure."""
        import numpy as np
        import rerun as rr

        get = getattr(self.robot, "camera_images", None)
        if get is None:
            return
        try:
            images = get() or {}
            self._rec.set_time("step", sequence=self.steps)
            self._rec.set_time("wall_time", timestamp=time.time())
            for name, img in images.items():
                a = np.asarray(img)
                if a.ndim == 2:
                    self._rec.log(f"robot/camera/{name}", rr.DepthImage(a.astype(np.float32), meter=1.0))
                else:
                    self._rec.log(f"robot/camera/{name}", rr.Image(a))
        except Exception as e:  # noqa: BLE001 - recording must not stop the search
            log.warning("robot %s: camera images not recorded: %s: %s", self.robot_id, type(e).__name__, e)

    def _close_recording(self) -> None:
        if self._rec is not None:
            self._rec.flush()
            self._rec.disconnect()
            self._rec = None

    def _record(self, action, ok, confirmed, plan_s, update_s) -> None:
        rec = StepRecord(self.steps, action, ok, tuple(confirmed), plan_s, update_s, tuple(self._warnings))
        self._warnings = []
        self.history.append(rec)
        if self.on_step is not None:
            self.on_step(rec)

    def _stop_robot(self) -> None:
        try:
            self.robot.stop()
        except Exception as e:  # noqa: BLE001
            log.warning("robot.stop() failed: %s", e)
