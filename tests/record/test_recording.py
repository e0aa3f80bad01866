"""Recorded simulated searches read back with Rerun's own reader (``rerun.chunk.RrdReader``,
``rerun rrd verify``), over a real loopback server and the real client."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from genmos.client.types import Find, MoveViewpoint
from genmos.record.read import read_rows
from genmos.record.sim import recording_connect, with_truth
from genmos.record.view import rerun_executable
from genmos.sim.scene import load_scene
from genmos.sim.trial import TrialSpec, connect, run_trial

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "scenes" / "small-room.yaml"
SPEC = TrialSpec(planner="pouct", prior="occupancy", planner_params={"num_sims": 80}, max_steps=25)
ROBOT = "rec-1"


def _actions(history) -> list[tuple]:
    """What a search did, step by step: moves by node and goal, Finds by the ids declared."""
    out = []
    for r in history:
        a = r.action
        if isinstance(a, MoveViewpoint):
            out.append(("move", a.node_id, tuple(np.round(a.goal.as_array(), 6)), r.confirmed))
        else:
            assert isinstance(a, Find)
            out.append(("find", tuple(a.object_ids), r.confirmed))
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded POUCT search (seed 0); the server's beliefs at the end; the recording's rows."""
    scene = load_scene(SCENE)
    rec_dir = tmp_path_factory.mktemp("rec")
    with recording_connect(rec_dir) as (client, _address, server):
        out = run_trial(client, scene, SPEC, seed=0, trial=0, robot_id=ROBOT, on_step=with_truth(server, ROBOT),
                        keep_agent=True)
        beliefs = client.get_object_beliefs(ROBOT, top_k=server.recorder.top_k)
        client.delete_agent(ROBOT)  # closes the recording
        server.recorder.flush()
        assert server.recorder.errors == 0
        (path,) = server.recorder.paths
    return {"out": out, "beliefs": beliefs, "path": path, "rows": read_rows(path), "scene": scene}


def test_the_file_verifies_with_rerun_and_holds_the_entities(recorded):
    exe = rerun_executable()
    assert exe is not None
    done = subprocess.run([exe, "rrd", "verify", str(recorded["path"])], capture_output=True, text=True,
                          timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    rows = recorded["rows"]
    ids = recorded["scene"].object_ids
    expected = {"world/region", "world/cloud", "world/occupancy", "world/camera", "world/camera_path",
                "world/view_graph/nodes", "world/view_graph/edges", "planner/num_sims", "planner/max_depth",
                "planner/planning_time_s", "search/num_found", "events", "truth/obstacles"}
    expected |= {f"world/belief/{i}" for i in ids} | {f"truth/objects/{i}" for i in ids}
    expected |= {f"world/found/{i}" for i in recorded["out"].record["found"]}
    assert expected <= set(rows), expected - set(rows)
    for static in ("world/region", "truth/obstacles", *(f"truth/objects/{i}" for i in ids)):
        assert all(r.get("step") is None for r in rows[static]), static
    # the truth is where the simulator put the targets
    for oid in ids:
        (row,) = rows[f"truth/objects/{oid}"]
        assert np.allclose(row["Boxes3D:centers"][0], recorded["out"].positions[oid], atol=1e-5)
    occ = rows["world/occupancy"][0]["Boxes3D:centers"]
    assert len(occ) > 100  # the room's surfaces


def test_one_camera_pose_per_step_along_the_robot_path(recorded):
    out = recorded["out"]
    poses = [r for r in recorded["rows"]["world/camera"] if r.get("Transform3D:translation")]
    steps = [r["step"] for r in poses]
    assert steps == list(range(out.record["steps"] + 1))  # step 0 = the first observation
    logged = np.array([r["Transform3D:translation"][0] for r in poses])
    path = np.array(out.robot.trajectory)[:, :3]
    # every logged pose is a place the robot was, and every place it went was logged
    d = np.linalg.norm(logged[:, None] - path[None], axis=2)
    assert d.min(axis=1).max() < 1e-4 and d.min(axis=0).max() < 1e-4
    assert np.allclose(logged[-1], out.robot.camera_pose().as_array()[:3], atol=1e-5)


def test_belief_entities_hold_what_the_server_reports(recorded):
    rows = recorded["rows"]
    for oid, b in recorded["beliefs"].items():
        last = rows[f"world/belief/{oid}"][-1]
        assert last["step"] == recorded["out"].record["steps"]
        probs = np.array(last["prob"])
        assert probs.sum() == pytest.approx(float(b.probs.sum()), rel=1e-6)
        assert np.allclose(probs, b.probs, rtol=1e-5, atol=1e-9)
        assert np.allclose(np.array(last["Boxes3D:centers"]), b.centers, atol=1e-5)
        mass = rows[f"belief/{oid}/top_mass"][-1]["Scalars:scalars"][0]
        assert mass == pytest.approx(float(b.probs.sum()), rel=1e-6)
    # one belief row per object per step
    n = recorded["out"].record["steps"] + 1
    assert all(len(rows[f"world/belief/{oid}"]) == n for oid in recorded["beliefs"])


def test_found_objects_are_marked_at_the_step_they_were_found(recorded):
    out = recorded["out"]
    rows = recorded["rows"]
    found_at = {oid: r.step for r in out.search_result.history for oid in r.confirmed}
    assert set(found_at) == set(out.record["found"]) and found_at
    for oid, step in found_at.items():
        (row,) = rows[f"world/found/{oid}"]
        assert row["step"] == step
        assert row["Points3D:labels"] == [f"{oid} found (step {step})"]
    texts = [(r["step"], t) for r in rows["events"] for t in r["TextLog:text"]]
    finds = [r for r in out.search_result.history if isinstance(r.action, Find)]
    for r in finds:
        outcome = [t for s, t in texts if s == r.step and "-> confirmed" in t]
        assert outcome == [f"step {r.step}: Find {list(r.action.object_ids)} -> confirmed {list(r.confirmed)}"
                           + ("" if set(r.confirmed) == set(r.action.object_ids) else
                              f", wrong {[i for i in r.action.object_ids if i not in r.confirmed]}")]
    nf = [r["Scalars:scalars"][0] for r in rows["search/num_found"]]
    assert nf[-1] == len(out.record["found"]) and nf == sorted(nf)


def test_planner_stats_per_step(recorded):
    rows = recorded["rows"]
    steps = recorded["out"].record["steps"]
    sims = rows["planner/num_sims"]
    assert [r["step"] for r in sims] == list(range(1, steps + 1))
    assert all(r["Scalars:scalars"] == [80.0] for r in sims)  # the num_sims planner's budget
    assert all(r["Scalars:scalars"][0] > 0 for r in rows["planner/planning_time_s"])
    nodes = rows["world/view_graph/nodes"][0]["Points3D:positions"]
    assert len(nodes) >= 2


def test_recording_does_not_change_the_search(recorded):
    """Same seed, same num_sims planner, recording off: the same actions and outcome."""
    with connect(None) as (client, _address):
        plain = run_trial(client, recorded["scene"], SPEC, seed=0, trial=0, robot_id=ROBOT)
    assert _actions(plain.search_result.history) == _actions(recorded["out"].search_result.history)
    keys = ("success", "found", "false_finds", "steps", "path_length_m")
    assert {k: plain.record[k] for k in keys} == {k: recorded["out"].record[k] for k in keys}
