"""Checkpoints (``--state-dir``): a second server on the same directory continues every agent."""

from __future__ import annotations

import io
import logging
import os
import pickle

import numpy as np
import pytest
from server_scene import SMALL_YAML, START, scene_cloud

from genmos.client.client import GenMOSClient
from genmos.client.errors import FailedPreconditionError, NotFoundError
from genmos.client.types import Box3D, Detection, MoveViewpoint, Pose
from genmos.server import checkpoint as ck
from genmos.server.app import ServerConfigError, ServerSettings, create_server


def _start(state_dir):
    srv, port = create_server(ServerSettings(port=0, max_workers=4, state_dir=str(state_dir)))
    return srv, GenMOSClient(f"127.0.0.1:{port}", timeout=30.0)


def _stop(srv, client):
    client.close()
    srv.grpc_server.stop(0).wait()  # like a crash: the files stay (stop() would not delete them either)


def _beliefs(client, rid):
    return {k: (b.centers.tobytes(), b.probs.tobytes(), b.found) for k, b in client.get_object_beliefs(rid).items()}


def _robot(client, rid):
    rb = client.get_robot_belief(rid)
    return rb.camera_pose, rb.found, rb.state, rb.action_in_flight, rb.graph_nodes.tobytes(), rb.graph_edges.tobytes()


def test_restart_restores_every_agent_bitwise(tmp_path):
    srv, c = _start(tmp_path)
    try:
        c.create_agent("a", SMALL_YAML)  # CREATED only
        c.create_agent("b", SMALL_YAML)
        c.update_search_region("b", scene_cloud(), START)
        c.create_planner("b", num_sims=20)
        det = Detection("cup", 0.9, Box3D(Pose((0.7, -0.2, 0.9)), (0.2, 0.2, 0.2)))
        c.process_observation("b", START, [det], request_id="obs-1")
        action = c.plan_action("b")
        before = _beliefs(c, "b"), _robot(c, "b")
        assert before[1][3] == action.action_id
        assert len(list(tmp_path.glob("*.ckpt"))) == 2
    finally:
        _stop(srv, c)

    srv, c = _start(tmp_path)
    try:
        with pytest.raises(FailedPreconditionError):  # "a" is back, still without a region
            c.get_robot_belief("a")
        assert (_beliefs(c, "b"), _robot(c, "b")) == before
        # the replay log survived: the same request id is answered, not applied again
        again = c.process_observation("b", START, [det], request_id="obs-1")
        assert _beliefs(c, "b") == before[0] and again.found == ()
        # the in-flight action is still the one to report; then planning continues
        moved = action.goal if isinstance(action, MoveViewpoint) else START
        c.process_observation("b", moved, action_id=action.action_id)
        assert c.get_robot_belief("b").state == "planner_set"
        nxt = c.plan_action("b")
        assert nxt.action_id.split("-")[0] == str(int(action.action_id.split("-")[0]) + 1)
        c.delete_agent("b")
        assert len(list(tmp_path.glob("*.ckpt"))) == 1
        c.reset()
        assert list(tmp_path.glob("*.ckpt")) == []
    finally:
        _stop(srv, c)


def test_a_rejected_call_writes_nothing(tmp_path):
    srv, c = _start(tmp_path)
    try:
        c.create_agent("r", SMALL_YAML)
        c.update_search_region("r", scene_cloud(), START)
        store = srv.servicer.store
        saves, data = store.saves, ck.checkpoint_path(tmp_path, "r").read_bytes()
        with pytest.raises(FailedPreconditionError):
            c.plan_action("r")  # no planner yet
        assert store.saves == saves and ck.checkpoint_path(tmp_path, "r").read_bytes() == data
    finally:
        _stop(srv, c)


def test_corrupt_and_foreign_files_are_skipped(tmp_path, caplog):
    srv, c = _start(tmp_path)
    try:
        for rid in ("good", "bad", "moved"):
            c.create_agent(rid, SMALL_YAML)
        c.update_search_region("good", scene_cloud(), START)
        c.update_search_region("bad", scene_cloud(), START)
    finally:
        _stop(srv, c)
    bad = ck.checkpoint_path(tmp_path, "bad")
    bad.write_bytes(bad.read_bytes()[:-7])  # truncated body
    (tmp_path / "agent-cut.ckpt").write_bytes(ck.checkpoint_path(tmp_path, "good").read_bytes()[:40])  # cut header
    moved = ck.checkpoint_path(tmp_path, "moved")
    moved.rename(tmp_path / "agent-elsewhere.ckpt")  # a file whose name does not match its robot id
    (tmp_path / "notes.ckpt").write_bytes(b"hello")  # foreign
    good = ck.checkpoint_path(tmp_path, "good").read_bytes()
    v2 = good[: len(ck.MAGIC)] + (2).to_bytes(2, "little") + good[len(ck.MAGIC) + 2:]
    (tmp_path / "agent-future.ckpt").write_bytes(v2)  # another format version
    with caplog.at_level(logging.WARNING, logger="genmos.server.checkpoint"):
        srv, c = _start(tmp_path)
    try:
        assert srv.registry.robot_ids() == ["good"]
        assert c.get_robot_belief("good").state == "ready"
        with pytest.raises(NotFoundError):
            c.get_robot_belief("bad")
        msgs = " ".join(r.getMessage() for r in caplog.records)
        for what in ("checksum", "bad magic", "belongs in another file", "format version 2", "unreadable header"):
            assert what in msgs
    finally:
        _stop(srv, c)


def test_unpickler_loads_arrays_but_no_callables():
    assert np.array_equal(ck._AgentUnpickler(io.BytesIO(pickle.dumps(np.arange(3)))).load(), np.arange(3))
    for obj in (os.system, ck.CheckpointStore.save):
        with pytest.raises(pickle.UnpicklingError):
            ck._AgentUnpickler(io.BytesIO(pickle.dumps(obj))).load()


def test_an_unusable_state_dir_is_a_config_error(tmp_path):
    (tmp_path / "file").write_text("not a directory")
    with pytest.raises(ServerConfigError, match="--state-dir"):
        create_server(ServerSettings(port=0, state_dir=str(tmp_path / "file" / "sub")))
