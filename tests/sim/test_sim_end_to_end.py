"""A short simulated search over real loopback gRPC (in-process server) on the small scene."""

import dataclasses
import json
from pathlib import Path

import pytest

from genmos.sim.scene import load_scene
from genmos.sim.trial import RESULT_KEYS, TrialSpec, run_trial

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def client(sim_server):
    return sim_server[0]


@pytest.mark.parametrize("seed", [0, 1])
def test_small_room_targets_found(client, seed):
    # The time budget counts real planning time: make it far beyond any machine's speed, so
    # the outcome depends only on the fixed simulation count and the step budget.
    scene = dataclasses.replace(load_scene(REPO / "scenes" / "small-room.yaml"), budget_s=1e6)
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


def test_sim_cli_against_a_running_server(tmp_path, sim_server):
    from genmos.cli import main

    out = tmp_path / "t.jsonl"
    assert main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), "--planner", "random",
                 "--server", sim_server[1], "--json", str(out), "--quiet"]) == 0
    (rec,) = [json.loads(x) for x in out.read_text().splitlines()]
    assert rec["planner"] == "random" and rec["scene"] == "small-room"


def test_sim_cli_bad_inputs_give_a_message_not_a_traceback(tmp_path, capsys):
    from genmos.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text((REPO / "scenes" / "small-room.yaml").read_text().replace("budget_s: 60", "budget_s: -1"))
    assert main(["sim", "--scene", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "genmos sim: error:" in err and "bad.yaml:" in err and "budget_s" in err
    assert main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), "--config", str(tmp_path / "no.yaml")]) == 2
    assert "agent config file not found" in capsys.readouterr().err
    cfg = tmp_path / "agent.yaml"
    cfg.write_text("search_region: {octree_size: 33}\nobjects: [{id: cup}]\n")
    assert main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), "--config", str(cfg)]) == 2
    assert "octree_size" in capsys.readouterr().err
