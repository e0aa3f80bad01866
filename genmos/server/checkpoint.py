"""Agent checkpoints: ``genmos serve --state-dir DIR`` (format: docs/architecture.md, "Checkpoints").

:class:`CheckpointStore` writes one file per agent, ``DIR/agent-<sha256(robot_id)[:24]>.ckpt``,
atomically (temp file in DIR, fsync, rename, fsync of DIR) and reads them all back
at start; a file that is corrupt, truncated, of another format version or not a
checkpoint at all is skipped with a log line. :class:`CheckpointingServicer` is
the servicer with one hook: after every call that changed an agent and before its
reply is sent, the agent is written (under its lock), so whatever a client was told
succeeded survives ``kill -9``. DeleteAgent and Reset remove the files.

What is stored: the agent's config, lifecycle state, the action in flight
(id and planned action), the action-id counter, the request-id replay log (the last
applied request ids with their replies), the occupancy, every object's belief
(``OctreeBelief.to_bytes``, bitwise exact) and the rest of the search agent (pose,
found ids, view graph, numpy generator state, proven-visible cells, counters).
Not stored: the planner's search tree and the visibility/ray-casting caches, which
are derived data; a restored agent rebuilds its planner from its config (a fresh
tree, as after ``planner.reset()``), drawing the planner's generators from the
restored agent generator.
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import hashlib
import io
import json
import logging
import os
import pickle
import struct
import tempfile
import threading
import time
from pathlib import Path
from typing import ClassVar

from genmos.config import AgentConfig, PlannerConfig
from genmos.errors import UnknownAgentError
from genmos.proto.v1 import action_pb2, agent_pb2, observation_pb2
from genmos.server.registry import AgentEntry, AgentRegistry, AgentState, InFlight
from genmos.server.servicer import GenMOSServicer

log = logging.getLogger("genmos.server.checkpoint")

MAGIC = b"GENMOS-CKPT\n"
FORMAT_VERSION = 1
_PREFIX = struct.Struct("<HI")  # format version, header length
SUFFIX = ".ckpt"

# the reply messages a replay log holds, by full proto name
_REPLY_TYPES = {
    cls.DESCRIPTOR.full_name: cls
    for mod in (agent_pb2, observation_pb2, action_pb2)
    for name, cls in vars(mod).items()
    if name.endswith("Response") and hasattr(cls, "DESCRIPTOR")
}
# agent attributes kept out of the pickled remainder (stored otherwise, or derived)
_NOT_PICKLED = ("planner", "problem", "config", "reward", "_planner_config", "beliefs", "_vis_cache", "_paths")


class CheckpointError(ValueError):
    """A file that is not a readable checkpoint of this format; the message says why."""


class _AgentUnpickler(pickle.Unpickler):
    """Loads only the classes a search agent's state is made of (no arbitrary callables)."""

    _ALLOWED: ClassVar[frozenset] = frozenset({
        ("builtins", "set"), ("builtins", "frozenset"), ("builtins", "bytearray"), ("builtins", "complex"),
        ("numpy", "dtype"), ("numpy", "ndarray"), ("numpy._core.numeric", "_frombuffer"),
        ("numpy.core.numeric", "_frombuffer"), ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy.random._pickle", "__bit_generator_ctor"), ("numpy.random._pickle", "__generator_ctor"),
        ("numpy.random._pcg64", "PCG64"), ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
    })
    _PACKAGES = ("genmos.octree.", "genmos.planner.")

    def find_class(self, module, name):
        if (module, name) in self._ALLOWED:
            return super().find_class(module, name)
        if module.startswith(self._PACKAGES):
            obj = super().find_class(module, name)
            if isinstance(obj, type):
                return obj
        raise pickle.UnpicklingError(f"checkpoint names {module}.{name}, which an agent state never holds")


def checkpoint_path(state_dir: Path, robot_id: str) -> Path:
    return state_dir / f"agent-{hashlib.sha256(robot_id.encode()).hexdigest()[:24]}{SUFFIX}"


# --- encode / decode -------------------------------------------------------------------
def encode(entry: AgentEntry) -> bytes:
    """The checkpoint bytes of ``entry`` (call with ``entry.lock`` held)."""
    sections: list[bytes] = []
    layout: dict[str, list[int]] = {}

    def add(name: str, blob: bytes) -> None:
        layout[name] = [sum(len(s) for s in sections), len(blob)]
        sections.append(blob)

    agent = entry.agent
    header = {
        "format": FORMAT_VERSION,
        "robot_id": entry.robot_id,
        "state": entry.state.name,
        "config": entry.config.model_dump(mode="json"),
        "est_bytes": entry.est_bytes,
        "action_counter": _counter_value(entry),
        "in_flight": entry.in_flight.action_id if entry.in_flight else None,
        "replays": [
            [rid, fp.hex(), reply.DESCRIPTOR.full_name, base64.b64encode(reply.SerializeToString()).decode()]
            for rid, (fp, reply) in entry.replays._replies.items()
        ],
        "written_s": time.time(),
        "agent": None,
    }
    if agent is not None:
        for oid, belief in agent.beliefs.items():
            add("belief:" + oid, belief.to_bytes())
        state = {k: v for k, v in agent.__dict__.items() if k not in _NOT_PICKLED}
        occupancy = copy.copy(agent.occupancy)
        occupancy._cache = {}  # derived (solid/inflated grids, the ray-casting scene)
        state["occupancy"] = occupancy
        planned = entry.in_flight.planned if entry.in_flight else None
        if planned is not None:
            planned = dataclasses.replace(planned, action=None)  # the tree's action object is derived
        add("agent", pickle.dumps({"state": state, "planned": planned}, protocol=5))
        header["agent"] = {
            "config": agent.config.model_dump(mode="json"),
            "planner": None if agent._planner_config is None else agent._planner_config.model_dump(mode="json"),
            "objects": list(agent.beliefs),
        }
    body = b"".join(sections)
    header["sections"] = layout
    header["body_sha256"] = hashlib.sha256(body).hexdigest()
    head = json.dumps(header, separators=(",", ":")).encode()
    return MAGIC + _PREFIX.pack(FORMAT_VERSION, len(head)) + head + body


def _counter_value(entry: AgentEntry) -> int:
    """Action ids issued so far (the counter's next value minus one, without consuming it)."""
    return int(repr(entry._counter)[len("count("):-1]) - 1


def decode(data: bytes) -> AgentEntry:
    """An AgentEntry from checkpoint bytes; CheckpointError when they are not a valid checkpoint."""
    n = len(MAGIC) + _PREFIX.size
    if len(data) < n or data[: len(MAGIC)] != MAGIC:
        raise CheckpointError("not a GenMOS checkpoint (bad magic)")
    version, head_len = _PREFIX.unpack(data[len(MAGIC):n])
    if version != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint format version {version}, this server reads {FORMAT_VERSION}")
    try:
        header = json.loads(data[n:n + head_len])
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"unreadable header: {e}") from None
    body = data[n + head_len:]
    if hashlib.sha256(body).hexdigest() != header.get("body_sha256"):
        raise CheckpointError("body checksum mismatch (truncated or corrupt)")
    try:
        return _entry_from(header, body)
    except CheckpointError:
        raise
    except Exception as e:  # noqa: BLE001 - any decoding problem makes the file unusable
        raise CheckpointError(f"{type(e).__name__}: {e}") from None


def _entry_from(header: dict, body: bytes) -> AgentEntry:
    import itertools

    def section(name: str) -> bytes:
        off, length = header["sections"][name]
        return body[off:off + length]

    entry = AgentEntry(header["robot_id"], AgentConfig.model_validate(header["config"]), int(header["est_bytes"]))
    entry._counter = itertools.count(int(header["action_counter"]) + 1)
    for rid, fp, type_name, reply in header["replays"]:
        cls = _REPLY_TYPES.get(type_name)
        if cls is None:
            raise CheckpointError(f"replay log holds an unknown reply type {type_name!r}")
        entry.replays.store(rid, bytes.fromhex(fp), cls.FromString(base64.b64decode(reply)))
    planned = None
    if header["agent"] is not None:
        entry.agent, planned = _agent_from(header["agent"], section)
    if header["in_flight"] is not None:
        if planned is None:
            raise CheckpointError("an action is in flight but its planned action is missing")
        entry.in_flight = InFlight(action_id=header["in_flight"], planned=planned)
    entry._state = AgentState[header["state"]]
    return entry


def _agent_from(meta: dict, section):
    from genmos.octree.belief import OctreeBelief
    from genmos.planner.agent import SearchAgent
    from genmos.planner.planners import make_planner

    saved = _AgentUnpickler(io.BytesIO(section("agent"))).load()
    agent = SearchAgent.__new__(SearchAgent)
    agent.__dict__.update(saved["state"])
    agent.config = AgentConfig.model_validate(meta["config"])
    agent.reward = agent.config.reward
    agent.beliefs = {oid: OctreeBelief.from_bytes(section("belief:" + oid)) for oid in meta["objects"]}
    agent._vis_cache = {}
    agent._paths = None
    agent.problem = None
    agent.planner = None
    agent._planner_config = None
    if meta["planner"] is not None:
        agent._planner_config = PlannerConfig.model_validate(meta["planner"])
        agent.planner = make_planner(agent._planner_config, agent.rng)
    return agent, saved["planned"]


# --- the store -------------------------------------------------------------------------
class CheckpointStore:
    """Checkpoint files of one state directory (created if missing)."""

    def __init__(self, state_dir: str | Path):
        self.dir = Path(state_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()  # orders saves against removals
        self.saves = 0

    def save(self, entry: AgentEntry) -> None:
        """Write ``entry`` atomically (caller holds ``entry.lock``); a deleted entry is not written."""
        data = encode(entry)
        with self._lock:
            if entry.deleted:
                return
            path = checkpoint_path(self.dir, entry.robot_id)
            fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=SUFFIX, dir=self.dir)
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
            self._fsync_dir()
            self.saves += 1

    def remove(self, robot_id: str) -> None:
        with self._lock:
            checkpoint_path(self.dir, robot_id).unlink(missing_ok=True)
            self._fsync_dir()

    def remove_all(self) -> None:
        with self._lock:
            for p in self.dir.glob("agent-*" + SUFFIX):
                p.unlink(missing_ok=True)
            self._fsync_dir()

    def _fsync_dir(self) -> None:
        fd = os.open(self.dir, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def load_all(self) -> list[AgentEntry]:
        """Every readable checkpoint of the directory; each unreadable one is logged and skipped."""
        entries = []
        for tmp in self.dir.glob(".tmp-*" + SUFFIX):  # a write that never reached its rename
            tmp.unlink(missing_ok=True)
        for path in sorted(self.dir.glob("*" + SUFFIX)):
            try:
                entry = decode(path.read_bytes())
                if checkpoint_path(self.dir, entry.robot_id) != path:
                    raise CheckpointError(f"holds robot_id {entry.robot_id!r}, which belongs in another file")
            except (OSError, CheckpointError) as e:
                log.warning("skipping checkpoint %s: %s", path.name, e)
                continue
            entries.append(entry)
        return entries

    def restore_into(self, registry: AgentRegistry) -> int:
        """Add every readable checkpoint's agent to ``registry``; returns how many were restored."""
        n = 0
        for entry in self.load_all():
            try:
                registry.adopt(entry)
            except Exception as e:  # noqa: BLE001 - a limit or duplicate: skip this agent, keep starting
                log.warning("not restoring agent %s: %s", entry.robot_id, e)
                continue
            log.info("restored agent %s (%s)", entry.robot_id, entry.state.name)
            n += 1
        return n


class CheckpointingServicer(GenMOSServicer):
    """GenMOSServicer that writes an agent's checkpoint after each change, before the reply."""

    def __init__(self, store: CheckpointStore, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.store = store

    def _saved(self, robot_id: str, reply):
        try:
            entry = self.registry.get(robot_id)
        except UnknownAgentError:  # deleted meanwhile: nothing to keep
            return reply
        with entry.lock:
            self.store.save(entry)
        return reply

    def CreateAgent(self, request, context):
        return self._saved(request.robot_id, super().CreateAgent(request, context))

    def UpdateSearchRegion(self, request, context):
        return self._saved(request.robot_id, super().UpdateSearchRegion(request, context))

    def CreatePlanner(self, request, context):
        return self._saved(request.robot_id, super().CreatePlanner(request, context))

    def ProcessObservation(self, request, context):
        return self._saved(request.robot_id, super().ProcessObservation(request, context))

    def PlanAction(self, request, context):
        return self._saved(request.robot_id, super().PlanAction(request, context))

    def DeleteAgent(self, request, context):
        reply = super().DeleteAgent(request, context)
        self.store.remove(request.robot_id)
        return reply

    def Reset(self, request, context):
        reply = super().Reset(request, context)
        self.store.remove_all()
        return reply
