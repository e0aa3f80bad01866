"""End to end: ``genmos-movo`` + the fake rosbridge MOVO + a real GenMOS server.

The installed console script runs as a subprocess for the search itself, the Twisted
transport (txaio binds one framework per process) and Ctrl-C; the failure paths call the
same ``main()`` in process (no interpreter start-up per test).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from genmos_clients.movo.main import main

from genmos.client.client import GenMOSClient
from genmos.client.errors import NotFoundError

SCRIPT = Path(sys.executable).with_name("genmos-movo")


def run(config: str, url: str, server: str, *extra: str, timeout=120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([str(SCRIPT), "--config", config, "--rosbridge", url, "--server", server,
                           "--max-steps", "12", *extra], capture_output=True, text=True, timeout=timeout, env=env, check=False)


def run_main(capsys, caplog, config: str, url: str, server: str, *extra: str) -> SimpleNamespace:
    """``main(argv)`` in this process; ``stderr`` holds what it printed and logged."""
    with caplog.at_level(logging.INFO):
        code = main(["--config", config, "--rosbridge", url, "--server", server, "--max-steps", "12", *extra])
    cap = capsys.readouterr()
    return SimpleNamespace(returncode=code, stdout=cap.out, stderr=cap.err + caplog.text)


def result(proc) -> dict:
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("transport", ["asyncio", "twisted"])
def test_genmos_movo_finds_the_cat(fake, config_file, server_address, transport):
    proc = run(config_file(transport=transport), fake.url, server_address)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = result(proc)
    assert out["success"] and out["found"] == ["cat"] and out["reason"] == "all_found"
    # the robot really moved: base goals in the map frame, torso/head trajectories on MOVO's joints
    assert fake.goals["/movo_move_base"] and all(
        g["target_pose"]["header"]["frame_id"] == "map" for g in fake.goals["/movo_move_base"])
    assert all(g["trajectory"]["joint_names"] == ["linear_joint"] for g in fake.goals[
        "/movo/torso_controller/follow_joint_trajectory"])
    assert all(g["trajectory"]["joint_names"] == ["pan_joint", "tilt_joint"] for g in fake.goals[
        "/movo/head_controller/follow_joint_trajectory"])
    assert _eventually(lambda: fake.speech) and "cat" in fake.speech[-1]  # the Find was spoken
    assert _eventually(lambda: fake.twists)  # stopped at the end


def test_an_aborted_move_base_goal_is_replanned(fake, config_file, server_address, capsys, caplog):
    fake.abort_base_goals = 1
    proc = run_main(capsys, caplog, config_file(), fake.url, server_address)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert result(proc)["success"]
    assert "move_base goal ended ABORTED" in proc.stderr
    assert "-> FAILED" in proc.stderr and "-> ok" in proc.stderr  # reported aborted, then the search went on
    assert len(fake.goals["/movo_move_base"]) >= 2


def _eventually(cond, timeout=10.0) -> bool:
    """Poll ``cond``: the fake handles frames on its own thread, maybe after the client returned."""
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.05)
    return cond()


def test_a_dropped_connection_stops_the_search_and_the_robot(fake, config_file, server_address, capsys, caplog):
    fake.drop_on_base_goal = 2
    try:
        proc = run_main(capsys, caplog, config_file(robot_id="movo-drop"), fake.url, server_address, "--keep-agent")
        assert proc.returncode == 2, proc.stderr[-3000:]
        assert "rosbridge connection to ws://127.0.0.1" in proc.stderr and "lost" in proc.stderr
        assert "the robot failed" in proc.stderr
        assert result(proc)["reason"] == "robot_failed"
        # after roslibpy reconnected, stop() reached the robot: the dangling base goal cancelled, a zero twist
        assert _eventually(lambda: any(a == "/movo_move_base" for a, _ in fake.cancels) and fake.twists), \
            proc.stderr[-3000:]
        assert fake.twists[-1]["linear"] == {"x": 0.0, "y": 0.0, "z": 0.0}
        assert fake.connections == 2 and not fake.errors, fake.errors
        # the server kept the agent, and it is usable
        with GenMOSClient(server_address) as client:
            belief = client.get_robot_belief("movo-drop")
            assert belief.state and len(belief.graph_nodes) > 0
    finally:
        with GenMOSClient(server_address) as client, contextlib.suppress(NotFoundError):
            client.delete_agent("movo-drop")


def test_an_unreachable_rosbridge_exits_2_with_a_clear_message(config_file, server_address, capsys, caplog):
    proc = run_main(capsys, caplog, config_file(connect_timeout_s=1), "ws://127.0.0.1:9", server_address)
    assert proc.returncode == 2
    assert "cannot reach rosbridge at ws://127.0.0.1:9 within" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_bad_rosbridge_url_is_refused_by_the_parser(config_file, server_address, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--config", config_file(), "--rosbridge", "http://robot:9090", "--server", server_address])
    assert e.value.code == 2 and "must be a websocket URL like ws://HOST:9090" in capsys.readouterr().err


def test_bad_settings_exit_2_and_leave_nothing_on_the_server(config_file, server_address, capsys, caplog):
    proc = run_main(capsys, caplog, config_file(cloud_topc="/x"), "ws://127.0.0.1:9", server_address)
    assert proc.returncode == 2 and "unknown key(s) in movo: cloud_topc" in proc.stderr
    with GenMOSClient(server_address) as client, pytest.raises(NotFoundError):
        client.get_robot_belief("movo-test")


def test_ctrl_c_mid_move_stops_the_robot_and_exits_130(fake, config_file, server_address):
    fake.hang_base_goals = True  # the first base goal never ends: the client waits in move_to
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # the child takes Ctrl-C as at a terminal even when pytest runs where SIGINT is ignored (`cmd &`):
    # an ignored SIGINT is inherited through exec, a handler is not
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen([str(SCRIPT), "--config", config_file(), "--rosbridge", fake.url, "--server",
                                 server_address], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        deadline = time.monotonic() + 60
        while not fake.goals["/movo_move_base"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert fake.goals["/movo_move_base"], "the client never sent a base goal"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted; the robot was stopped" in err
    assert _eventually(lambda: any(a == "/movo_move_base" for a, _ in fake.cancels) and fake.twists)  # cancelled
