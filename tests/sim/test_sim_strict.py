"""The stricter simulator: Find location tolerance and false finds, detector miscalibration reaching
the agent, uniform placement in free space, the format's optional keys and v1 files unchanged."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from genmos.client.types import Find
from genmos.config import load_agent_config
from genmos.sim.agent_config import agent_config_dict, agent_rates
from genmos.sim.robot import SimRobot, SimWorld
from genmos.sim.scene import SceneDataMissing, SceneError, load_scene, place_objects

REPO = Path(__file__).resolve().parents[2]

OPEN = """\
version: 1
region: {center: [0, 0, 1], size: [4, 4, 2]}
robot:
  start: {position: [-1, 0, 1], yaw_deg: 0}
  camera: {fov_deg: 90, aspect: 1.0, near: 0.1, far: 3.0}
objects:
  - {id: a, size: 0.2, position: [1, 0, 1]}
  - {id: b, size: 0.2, position: [-1.5, 1.5, 1]}
"""


def _robot(text=OPEN, res=0.1):
    s = load_scene("s.yaml", text=text)
    w = SimWorld(s, {"a": np.array([1.0, 0, 1]), "b": np.array([-1.5, 1.5, 1])}, res=res)
    return SimRobot(w, np.random.default_rng(0))


def test_find_needs_the_location_within_the_box_grown_by_one_cell():
    r = _robot()
    # a's box: x 0.9..1.1; grown by the 0.1 m cell: 0.8..1.2
    assert r.signal_find(Find("f", ("a",), {"a": (1.19, 0.05, 1.0)})) == ["a"]
    r = _robot()
    assert r.signal_find(Find("f", ("a",), {"a": (1.25, 0.0, 1.0)})) == []
    assert r.signal_find(Find("f", ("a",))) == []  # no location declared
    assert r.false_finds == 2 and r.false_find_reasons == {"not_visible": 0, "wrong_location": 2}
    assert r.found == []
    # the tolerance follows the trial's cell size, or the scene's find_tolerance
    assert _robot(res=0.2).signal_find(Find("f", ("a",), {"a": (1.25, 0.0, 1.0)})) == ["a"]
    r = _robot(OPEN + "find_tolerance: 0.0\n")
    assert r.signal_find(Find("f", ("a",), {"a": (1.12, 0.0, 1.0)})) == []
    assert r.signal_find(Find("f", ("a",), {"a": (1.08, 0.0, 1.0)})) == ["a"]


def test_every_other_declared_id_is_a_false_find():
    r = _robot()  # b is behind the camera (not visible); a is in view
    got = r.signal_find(Find("f", ("a", "b"), {"a": (1.0, 0.0, 1.0), "b": (-1.5, 1.5, 1.0)}))
    assert got == ["a"] and r.found == ["a"]
    assert r.false_finds == 1 and r.false_find_reasons == {"not_visible": 1, "wrong_location": 0}


def test_false_finds_reach_the_trial_record_and_are_not_confirmed_to_the_agent(sim_server):
    from genmos.sim.trial import TrialSpec, run_trial

    # the agent's location for a label-only detection is a visible cell of its belief: with a zero
    # tolerance and a 0.04 m target it is almost never inside the box, so its Finds are false
    scene = load_scene("s.yaml", text="""\
version: 1
region: {center: [0, 0, 0.75], size: [1.6, 1.6, 1.6]}
robot:
  start: {position: [-0.7, 0, 0.8], yaw_deg: 0}
obstacles:
  - {name: floor, min: [-0.8, -0.8, -0.05], max: [0.8, 0.8, -0.01]}
objects:
  - {id: a, size: 0.04, position: [0.3, 0.0, 0.8]}
detector: {true_positive: 1.0, boxes: false}
find_tolerance: 0.0
budget_s: 20
""")
    out = run_trial(sim_server[0], scene, TrialSpec(planner="greedy", max_steps=6), seed=0)
    rec = out.record
    assert rec["false_finds"] >= 1 and rec["false_finds"] == out.robot.false_finds
    assert rec["false_find_reasons"] == out.robot.false_find_reasons
    assert "a" not in rec["found"] and not rec["success"]


def test_miscalibration_reaches_the_agent_config():
    s = load_scene("s.yaml", text=OPEN + "detector: {true_positive: 0.7, false_positive: 0.02}\n"
                   "agent_detector: {true_positive: 0.95}\n")
    assert agent_rates(s) == (0.95, 0.02)  # false_positive not given: the true rate
    assert agent_rates(s, false_positive=0.0) == (0.95, 0.0)
    cfg = load_agent_config(agent_config_dict(s, None, agent_false_positive=0.1))
    assert {(cfg.detector(o).true_positive, cfg.detector(o).false_positive) for o in ("a", "b")} == {(0.95, 0.1)}
    assert s.detector.true_positive == 0.7  # the simulator keeps its true rates


def test_sim_cli_flag_gives_the_agent_other_rates(tmp_path, sim_server):
    from genmos.cli import main

    out = tmp_path / "t.jsonl"
    assert main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), "--planner", "greedy",
                 "--server", sim_server[1],
                 "--agent-true-positive", "0.6", "--agent-false-positive", "0.01", "--json", str(out),
                 "--quiet", "--max-steps", "3"]) == 0
    (rec,) = [json.loads(x) for x in out.read_text().splitlines()]
    assert (rec["agent_true_positive"], rec["agent_false_positive"]) == (0.6, 0.01)


def test_sim_cli_rejects_a_rate_outside_0_1(capsys):
    from genmos.cli import main

    with pytest.raises(SystemExit):
        main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), "--agent-true-positive", "1.5"])
    assert "must be in [0, 1]" in capsys.readouterr().err


FREE = """\
version: 1
region: {center: [0, 0, 0.5], size: [2, 2, 1]}
robot:
  start: {position: [-0.9, 0, 0.5]}
obstacles:
  - {name: block, min: [0.2, -0.8, 0.0], max: [0.8, 0.8, 0.6]}
objects:
  - {id: a, size: 0.2, place: free}
"""


def test_place_free_is_uniform_over_free_space():
    s = load_scene("f.yaml", text=FREE)
    c = np.array([place_objects(s, seed)["a"] for seed in range(800)])
    h = 0.1
    assert (c - h >= s.region_min - 1e-9).all() and (c + h <= s.region_max + 1e-9).all()
    inside = ((c + h > [0.2, -0.8, 0.0]) & (c - h < [0.8, 0.8, 0.6])).all(axis=1)
    assert not inside.any()
    # centers live in [-0.9, 0.9]^2 x [0.1, 0.9] minus the block grown by 0.1 (x 0.1..0.9,
    # y -0.9..0.9, z 0.1..0.7): volume 2.592 - 0.864 = 1.728, of which x < 0 holds 1.296 (0.75)
    # and z > 0.7 holds 1.8 * 1.8 * 0.2 = 0.648 (0.375)
    for frac, expected in (((c[:, 0] < 0).mean(), 0.75), ((c[:, 2] > 0.7).mean(), 0.375)):
        sigma = np.sqrt(expected * (1 - expected) / len(c))
        assert abs(frac - expected) < 4 * sigma, (frac, expected)


V1_TEXTS = [(REPO / "scenes" / "two-tables.yaml"), (REPO / "scenes" / "small-room.yaml")]


@pytest.mark.parametrize("path", V1_TEXTS, ids=lambda p: p.name)
def test_v1_files_load_unchanged(path):
    s = load_scene(path)
    explicit = yaml.safe_load(path.read_text())
    explicit["robot"].update({"base": {"type": "free", "radius": 0.25, "height": 0.5, "floor": 0.0},
                              "clearance": 0.02, "path_res": 0.1})
    e = load_scene(path.name, text=yaml.safe_dump(explicit))
    for f in ("region_center", "region_size", "start_position", "camera", "linear_speed", "angular_speed",
              "reach_min", "reach_max", "obstacles", "objects", "detector", "budget_s", "base", "clearance",
              "path_res", "find_tolerance", "agent_detector"):
        assert getattr(s, f) == getattr(e, f), f
    assert s.base.type == "free" and s.find_tolerance is None and s.agent_detector.true_positive is None


def test_extends_inherits_and_replaces_keys(tmp_path):
    (tmp_path / "cloud.npy").write_bytes(b"")
    np.save(tmp_path / "cloud.npy", np.array([[0.5, 0.5, 0.5]], dtype=np.float32))
    (tmp_path / "base.yaml").write_text(OPEN + "environment_cloud: cloud.npy\nbudget_s: 99\n")
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "child.yaml").write_text("version: 1\nextends: ../base.yaml\nbudget_s: 42\n"
                                    "objects:\n  - {id: z, size: 0.1, place: free}\n")
    s = load_scene(sub / "child.yaml")
    assert s.name == "child" and s.budget_s == 42 and s.object_ids == ["z"]
    assert s.camera.fov_deg == 90 and len(s.environment_cloud) == 1  # inherited, cloud found beside the base
    (sub / "bad.yaml").write_text("version: 1\nextends: ../base.yaml\nbudget_s: -1\n")
    with pytest.raises(SceneError, match=r"bad.yaml:3: budget_s"):
        load_scene(sub / "bad.yaml")
    (sub / "gone.yaml").write_text("version: 1\nextends: ../nothing.yaml\n")
    with pytest.raises(SceneDataMissing, match=r"gone.yaml:2: extends: file not found"):
        load_scene(sub / "gone.yaml")


def test_shared_data_paths(tmp_path, monkeypatch):
    np.save(tmp_path / "pts.npy", np.array([[0.1, 0.2, 0.3]], dtype=np.float32))
    text = OPEN + "environment_cloud: $GENMOS_DATA/pts.npy\n"
    monkeypatch.setenv("GENMOS_DATA", str(tmp_path))
    assert load_scene("s.yaml", text=text).environment_cloud_path == tmp_path / "pts.npy"
    monkeypatch.setenv("GENMOS_DATA", str(tmp_path / "absent"))
    with pytest.raises(SceneDataMissing, match="environment_cloud: file not found"):
        load_scene("s.yaml", text=text)


@pytest.mark.parametrize("snippet, key", [
    ("  base: {type: hover}\n", "robot.base.type"),
    ("  base: {type: mobile, height: -1}\n", "robot.base.height"),
    ("  clearance: -0.1\n", "robot.clearance"),
    ("  path_res: 0.001\n", "robot.path_res"),
])
def test_bad_optional_robot_keys_name_the_key(snippet, key):
    text = OPEN.replace("  camera:", snippet + "  camera:")
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        load_scene("bad.yaml", text=text)


@pytest.mark.parametrize("extra, key", [
    ("find_tolerance: -1\n", "find_tolerance"),
    ("agent_detector: {true_positive: 2}\n", "agent_detector.true_positive"),
    ("agent_detector: {recall: 0.5}\n", "agent_detector.recall"),
])
def test_bad_optional_top_keys_name_the_key(extra, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        load_scene("bad.yaml", text=OPEN + extra)


def test_every_repository_scene_says_what_makes_it_hard(monkeypatch):
    for path in sorted((REPO / "scenes").glob("*.yaml")):
        try:
            s = load_scene(path)
        except SceneDataMissing:
            continue  # lab121 scenes without the shared data
        assert "Hard because" in s.comment, path.name
        pos = place_objects(s, 0)
        assert set(pos) == set(s.object_ids)


def test_placement_override_replaces_fixed_positions():
    from genmos.errors import InvalidConfigError
    from genmos.sim.trial import with_placement

    s = load_scene(REPO / "scenes" / "small-room.yaml")
    assert with_placement(s, None) is s
    f = with_placement(s, "free")
    assert all(o.place == "free" and o.positions is None for o in f.objects)
    fixed = place_objects(s, 0)
    drawn = place_objects(f, 0)
    assert not np.allclose(drawn["cup"], fixed["cup"])
    with pytest.raises(InvalidConfigError):
        with_placement(s, "shelf")
