"""End to end: the installed ``genmos-movo`` script + the fake rosbridge MOVO + a real GenMOS server."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import grpc
import pytest

from genmos.client.client import GenMOSClient

SCRIPT = Path(sys.executable).with_name("genmos-movo")


def run(config: str, url: str, server: str, *extra: str, timeout=120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([str(SCRIPT), "--config", config, "--rosbridge", url, "--server", server,
                           "--max-steps", "12", *extra], capture_output=True, text=True, timeout=timeout, env=env)


def result(proc) -> dict:
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_genmos_movo_finds_the_cat(fake, config_file, server_address):
    proc = run(config_file(), fake.url, server_address)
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
    assert fake.speech and "cat" in fake.speech[-1]  # the Find was spoken
    assert fake.twists  # stopped at the end
