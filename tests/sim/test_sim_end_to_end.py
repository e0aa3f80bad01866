"""A short simulated search over real loopback gRPC (in-process server) on the small scene."""

import json
from pathlib import Path

import pytest

from genmos.sim.scene import load_scene
from genmos.sim.trial import RESULT_KEYS, TrialSpec, connect, run_trial

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def client():
    with connect(None) as (c, _address):
        yield c


@pytest.mark.parametrize("seed", [0, 1])
def test_small_room_targets_found(client, seed):
    scene = load_scene(REPO / "scenes" / "small-room.yaml")
    spec = TrialSpec(planner="pouct", prior="occupancy", planner_params={"num_sims": 300}, max_steps=80)
    out = run_trial(client, scene, spec, seed=seed, trial=seed)
    rec = out.record
    assert tuple(rec) == RESULT_KEYS
    assert rec["success"], rec
    assert rec["found"] == ["cup", "toy"] and rec["num_objects"] == 2
    assert rec["total_time_s"] <= scene.budget_s
    # total = planning + update + motion (motion may be 0: both targets can be in view from the start)
    assert rec["total_time_s"] >= rec["planning_time_s"] + out.robot.motion_time_s
    assert rec["planning_time_s"] > 0 and rec["steps"] >= 1
    assert rec["path_length_m"] == pytest.approx(out.robot.path_length_m, abs=1e-3)
    assert out.robot.found and set(out.robot.found) == {"cup", "toy"}  # ground truth agrees
    json.dumps(rec)


def test_sim_cli_writes_json_lines(tmp_path, capsys):
    from genmos.cli import main

    out = tmp_path / "trials.jsonl"
    rc = main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), "--planner", "greedy", "--trials", "2",
               "--seed", "5", "--json", str(out), "--quiet"])
    assert rc == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["seed"] for r in lines] == [5, 6]
    assert all(tuple(r) == RESULT_KEYS and r["planner"] == "greedy" for r in lines)
    assert "small-room greedy occupancy" in capsys.readouterr().out
