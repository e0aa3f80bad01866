"""genmos-spot end to end: the real bosdyn-client against the fake Spot (TLS, the SDK's servicers)
and a real GenMOS server; the success path through the installed console script, and the
failure paths (wrong credentials, refused and stalled moves, a dropped connection, a detection
in an unknown frame)."""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from genmos_clients.spot.main import main
from spot_test_config import AGENT_YAML, spot_section

from genmos.client.client import GenMOSClient
from genmos.client.errors import GenMOSClientError
from genmos.client.geometry import look_at, quat_to_matrix

SCRIPT = shutil.which("genmos-spot", path=str(Path(sys.executable).parent))


def _config(tmp_path, fake, **extra) -> Path:
    cfg = tmp_path / "spot.yaml"
    cfg.write_text(AGENT_YAML + spot_section(fake, **extra))
    return cfg


def _argv(cfg, server, *extra):
    return ["--config", str(cfg), "--robot", "127.0.0.1", "--server", server, *extra]


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _look_at_target(fake) -> None:
    """Put the hand where the camera sees the target (on table_b)."""
    view = look_at((0.1, 0.9, 1.1), (0.08, 1.58, 0.68))
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = quat_to_matrix(view.orientation), view.position
    fake.state.hand = m


def test_console_script_finds_the_target(tmp_path, fake, genmos_server, spot_env):
    assert SCRIPT, "the genmos-spot console script is not installed in this environment"
    server, _ = genmos_server
    env = {k: v for k, v in os.environ.items() if not k.startswith("BOSDYN_")} | spot_env
    proc = subprocess.run([SCRIPT, *_argv(_config(tmp_path, fake), server, "--max-steps", "20")],
                          env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = _last_json(proc.stdout)
    assert out["success"] and out["found"] == ["cat"] and out["reason"] == "all_found"
    st = fake.state
    assert st.commands[:2] == ["power_on", "stand"]  # power_on: true in the config
    assert "walk" in st.commands and "arm" in st.commands  # synchronized body + arm moves
    assert st.gripper == ["open", "close"]  # the Find signal
    assert st.commands[-1] == "stop" and st.stops == 1
    assert st.lease_holder == ""  # the lease was returned at exit
    assert fake.bridge.requests >= 2
    # the camera followed the moves: the hand went to several places, some far from its start
    path = np.array(st.hand_path)
    assert len(path) >= 2 and np.max(np.linalg.norm(path - [0.75, 0.0, 0.8], axis=1)) > 0.3


def test_wrong_credentials_exit_2_with_a_clear_message(tmp_path, fake, genmos_server):
    server, _ = genmos_server
    env = {k: v for k, v in os.environ.items() if not k.startswith("BOSDYN_")}
    env |= {"BOSDYN_CLIENT_USERNAME": "operator", "BOSDYN_CLIENT_PASSWORD": "wrong"}
    proc = subprocess.run([SCRIPT, *_argv(_config(tmp_path, fake), server)], env=env,
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert "refused the login of user 'operator'" in proc.stderr and "BOSDYN_CLIENT_PASSWORD" in proc.stderr
    assert "wrong" not in proc.stderr.replace("wrong credentials", "")  # the password is never printed
    assert fake.state.commands == [] and fake.state.lease_holder == ""
    with GenMOSClient(server) as c, pytest.raises(GenMOSClientError, match="NOT_FOUND"):
        c.get_robot_belief("spot-test")  # no agent was created


def test_missing_credentials_are_named(tmp_path, fake, genmos_server, monkeypatch, capsys):
    monkeypatch.delenv("BOSDYN_CLIENT_USERNAME", raising=False)
    monkeypatch.delenv("BOSDYN_CLIENT_PASSWORD", raising=False)
    assert main(_argv(_config(tmp_path, fake), genmos_server[0])) == 2
    err = capsys.readouterr().err
    assert "set BOSDYN_CLIENT_USERNAME and BOSDYN_CLIENT_PASSWORD" in err


def test_refused_and_stalled_moves_are_reported_and_replanned(tmp_path, fake, genmos_server, spot_env,
                                                              caplog, capsys):
    fake.state.refuse_moves = 1  # the first move: behavior fault (the robot refuses the command)
    fake.state.fail_arm_moves = 1  # the second: the arm stalls on the way
    caplog.set_level(logging.INFO)
    code = main(_argv(_config(tmp_path, fake), genmos_server[0], "--max-steps", "20", "--retry-failed-moves", "3"))
    assert code == 0, capsys.readouterr().err
    assert _last_json(capsys.readouterr().out)["found"] == ["cat"]
    st = fake.state
    assert st.commands.count("refused") == 1 and st.commands.count("arm_stalled") == 1
    text = caplog.text
    assert "Spot refused the move to node" in text and "BehaviorFaultError" in text
    assert "the arm did not reach the goal: STATUS_TRAJECTORY_STALLED" in text
    assert text.count("-> FAILED") == 2  # both reported aborted, then replanned


def test_a_dropped_connection_stops_the_search_and_the_robot(tmp_path, fake, genmos_server, spot_env,
                                                             caplog, capsys):
    server, _ = genmos_server
    fake.state.drop_after_moves = 2  # the fake's server goes down under the second move command
    stop_attempted = threading.Event()

    class _Watch(logging.Handler):
        def emit(self, record):
            if "cannot reach Spot to stop it" in record.getMessage():
                stop_attempted.set()

    watch = _Watch()
    logging.getLogger("genmos_clients.spot.robot").addHandler(watch)

    def come_back():  # the robot comes back once the client is trying to stop it
        if fake.stopped.wait(60) and stop_attempted.wait(60):
            fake.start()

    helper = threading.Thread(target=come_back, daemon=True)
    helper.start()
    caplog.set_level(logging.INFO)
    try:
        code = main(_argv(_config(tmp_path, fake), server, "--max-steps", "20", "--keep-agent"))
    finally:
        logging.getLogger("genmos_clients.spot.robot").removeHandler(watch)
        helper.join(5)
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert "the robot failed" in captured.err and _last_json(captured.out)["reason"] == "robot_failed"
    assert "failed on step" in caplog.text and "move_to" in caplog.text
    st = fake.state
    assert "dropped" in st.commands and st.commands[-1] == "stop" and st.stops == 1  # stopped after the drop
    with GenMOSClient(server) as c:  # the agent is intact: the aborted action was closed
        belief = c.get_robot_belief("spot-test")
        assert belief.action_in_flight == "" and belief.found == ()
        c.delete_agent("spot-test")


def test_a_detection_in_an_unknown_frame_is_dropped_with_a_warning(tmp_path, fake, genmos_server, spot_env,
                                                                    caplog, capsys):
    _look_at_target(fake)
    fake.state.unknown_frame = True
    caplog.set_level(logging.WARNING)
    cfg = _config(tmp_path, fake)
    code = main(_argv(cfg, genmos_server[0], "--max-steps", "1"))
    assert code == 1, capsys.readouterr().err  # the search went on (budget), no crash
    assert _last_json(capsys.readouterr().out)["found"] == []
    assert "dropped the detection of 'cat'" in caplog.text and "mystery_camera" in caplog.text
    # the same view with the detection in the image's own frame: the target is found from there
    fake.state.unknown_frame = False
    _look_at_target(fake)
    caplog.clear()
    assert main(_argv(cfg, genmos_server[0], "--max-steps", "10")) == 0
    assert _last_json(capsys.readouterr().out)["found"] == ["cat"] and "dropped" not in caplog.text


def test_ctrl_c_stops_the_robot_returns_the_lease_and_exits_130(tmp_path, fake, genmos_server, spot_env):
    import signal
    import time

    fake.state.world.label = "not_a_target"  # nothing is ever detected: the search runs on
    server, _ = genmos_server
    env = {k: v for k, v in os.environ.items() if not k.startswith("BOSDYN_")} | spot_env
    # the child takes Ctrl-C as at a terminal even when pytest runs where SIGINT is ignored (`cmd &`):
    # an ignored SIGINT is inherited through exec, a handler is not
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen([SCRIPT, *_argv(_config(tmp_path, fake), server, "--max-steps", "100")],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        deadline = time.monotonic() + 90
        while "arm" not in fake.state.commands and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "arm" in fake.state.commands, "the search never moved the arm"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted; the robot was stopped" in err
    assert fake.state.commands[-1] == "stop" and fake.state.stops == 1 and fake.state.lease_holder == ""
