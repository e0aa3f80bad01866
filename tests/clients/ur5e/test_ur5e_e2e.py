"""End to end: the ``genmos-ur5e`` console script (a subprocess) + the fake Viam machine (the SDK's
server, TLS + API key) + a real GenMOS server find the cup; and the failure paths: a refused
move (replanned), credentials wrong or missing (exit 2, clear message), the machine going away
mid-search (exit 2, stop attempted, the server's agent intact)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from ur5e_helpers import API_KEY, API_KEY_ID, section

from genmos.client.client import GenMOSClient
from genmos.client.errors import NotFoundError

ROOT = Path(__file__).resolve().parents[3]
SCRIPT = shutil.which("genmos-ur5e", path=str(Path(os.sys.executable).parent))


def write_config(tmp_path, robot_id, **over) -> Path:
    """configs/ur5e.yaml with a fast deterministic planner and the fake's connection settings."""
    data = yaml.safe_load((ROOT / "configs" / "ur5e.yaml").read_text())
    data["planner"] = {"type": "pouct", "num_sims": 60, "max_depth": 4}
    data["view_graph"].update(num_candidates=120)
    data["detectors"]["cup"].update(fov_deg=60, aspect=1.0, near=0.1, far=1.2, true_positive=0.9,
                                    false_positive=0.01)
    own = data["ur5e"]
    own.update(section(**over))
    own["robot_id"] = robot_id
    path = tmp_path / f"{robot_id}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run(config: Path, viam: str, server: str, *extra, env_over=None):
    env = {k: v for k, v in os.environ.items() if not k.startswith("VIAM_")}
    env.update(env_over or {})
    return subprocess.run([SCRIPT, "--config", str(config), "--viam", viam, "--server", server, *extra],
                          capture_output=True, text=True, env=env, timeout=240, check=False)


TLS = {"connection": {"credentials": "api_key", "insecure": False, "disable_webrtc": True}}
KEYS = {"VIAM_API_KEY": API_KEY, "VIAM_API_KEY_ID": API_KEY_ID}


def test_console_script_finds_the_cup_with_an_api_key_and_a_refused_move(tmp_path, fake_viam, genmos_server):
    assert SCRIPT, "the genmos-ur5e console script is installed"
    fake = fake_viam(secure=True, refuse_moves=[0], extra_labels=["person"])
    cfg = write_config(tmp_path, "ur5e-e2e", **TLS)
    proc = run(cfg, fake.address, genmos_server, "--max-steps", "30", "--retry-failed-moves", "30", env_over=KEYS)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["success"] and out["found"] == ["cup"] and out["reason"] == "all_found"
    assert fake.details("authenticate") == [API_KEY_ID]
    assert fake.count("refused_unauthenticated") == 0
    moves = fake.details("move_to_position")
    assert len(moves) >= 2                                       # the refused first move, then replanned
    assert "FAILED" in proc.stderr and "refused the move" in proc.stderr
    assert fake.count("gripper_open") >= 1 and fake.count("gripper_grab") >= 1   # Find signalled
    assert fake.count("arm_stop") >= 1 and fake.count("gripper_stop") >= 1       # stopped at the end
    assert "'person' is not a search target" in proc.stderr   # unknown vision class: warned, ignored
    assert all("person" in d for d in fake.details("get_detections"))


def test_wrong_or_missing_credentials_exit_2_with_a_clear_message(tmp_path, fake_viam, genmos_server):
    fake = fake_viam(secure=True)
    cfg = write_config(tmp_path, "ur5e-creds", **TLS)
    wrong = run(cfg, fake.address, genmos_server, env_over={**KEYS, "VIAM_API_KEY": "not-the-key"})
    assert wrong.returncode == 2
    assert "refused the API key" in wrong.stderr and "VIAM_API_KEY" in wrong.stderr
    missing = run(cfg, fake.address, genmos_server)
    assert missing.returncode == 2
    assert "set the environment variables VIAM_API_KEY and VIAM_API_KEY_ID" in missing.stderr
    assert fake.count("move_to_position") == 0 and fake.count("get_point_cloud") == 0
    with GenMOSClient(genmos_server) as c, pytest.raises(NotFoundError):   # no agent was created
        c.get_robot_belief("ur5e-creds")


def test_machine_going_away_mid_search_exits_2_and_keeps_the_agent(tmp_path, fake_viam, genmos_server):
    fake = fake_viam(drop_on_move=1)
    cfg = write_config(tmp_path, "ur5e-drop")
    proc = run(cfg, fake.address, genmos_server, "--keep-agent", "--max-steps", "10")
    assert proc.returncode == 2, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["reason"] == "robot_failed" and not out["success"]
    assert fake.count("dropped") == 1
    assert "lost the Viam machine" in proc.stderr
    assert "robot.stop() failed: stop could not reach the machine" in proc.stderr   # stop was attempted
    with GenMOSClient(genmos_server) as c:
        belief = c.get_robot_belief("ur5e-drop")                  # the agent is intact, nothing in flight
        assert belief.action_in_flight == "" and belief.state == "planner_set"   # ready to plan again
        c.delete_agent("ur5e-drop")


def test_bad_ur5e_section_exits_2_naming_the_key(tmp_path, genmos_server):
    cfg = write_config(tmp_path, "ur5e-badcfg", armm="arm-1")
    proc = run(cfg, "127.0.0.1:1", genmos_server)
    assert proc.returncode == 2 and "unknown key(s) in ur5e: armm" in proc.stderr


def test_sigterm_mid_search_stops_the_arm_and_exits_130(tmp_path, fake_viam, genmos_server):
    import signal
    import time

    fake = fake_viam()
    cfg = write_config(tmp_path, "ur5e-term")
    env = {k: v for k, v in os.environ.items() if not k.startswith("VIAM_")}
    proc = subprocess.Popen([SCRIPT, "--config", str(cfg), "--viam", fake.address, "--server", genmos_server,
                             "--max-steps", "50"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        for _ in range(1200):                                    # until the first move arrived (<= 120 s)
            if fake.count("move_to_position") or proc.poll() is not None:
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted; the robot was stopped" in err
    assert fake.count("arm_stop") == 1 and fake.count("gripper_stop") == 1


def test_a_missing_resource_is_named(tmp_path, fake_viam, genmos_server):
    fake = fake_viam()
    cfg = write_config(tmp_path, "ur5e-noarm", arm="ur5e-arm")
    proc = run(cfg, fake.address, genmos_server)
    assert proc.returncode == 2
    assert 'No arm with name "ur5e-arm"' in proc.stderr and "rdk:component:arm/arm-1" not in proc.stderr
    assert "arm/arm-1" in proc.stderr
