"""Scene -> agent config, result summaries, the thesis table writer and the picture."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from genmos.config import load_agent_config
from genmos.sim.agent_config import agent_config_yaml, octree_size_for
from genmos.sim.scene import load_scene, place_objects
from genmos.sim.trial import format_table, summarize

REPO = Path(__file__).resolve().parents[2]


def test_octree_size_covers_region():
    assert octree_size_for((3.2, 3.2, 2.4), 0.1) == 32
    assert octree_size_for((3.2, 3.2, 2.4), 0.2) == 16
    assert octree_size_for((3.3, 1.0, 1.0), 0.1) == 64
    assert octree_size_for((1.6, 1.6, 1.2), 0.1) == 16


@pytest.mark.parametrize("prior", ["uniform", "occupancy", "groundtruth"])
def test_derived_config_validates(prior):
    scene = load_scene(REPO / "scenes" / "two-tables.yaml")
    pos = place_objects(scene, 3)
    cfg = load_agent_config(agent_config_yaml(scene, pos, prior=prior, res=0.2, planner={"type": "greedy"}, seed=3))
    sr = cfg.search_region
    assert (sr.octree_size, sr.res, sr.region_size, sr.center) == (16, 0.2, (3.2, 3.2, 2.4), (0.0, 0.0, 1.1))
    assert sr.prior_from_occupancy is (prior == "occupancy")
    assert cfg.planner.type == "greedy" and cfg.seed == 3
    assert [o.id for o in cfg.objects] == ["cup", "toy"] and cfg.objects[0].size == (0.126,) * 3
    d = cfg.detector("cup")
    assert (d.fov_deg, d.near, d.far, d.true_positive) == (60, 0.2, 2.0, 0.9)
    assert cfg.view_graph.reach_min == (-1.5, -1.5, 0.25)
    if prior == "groundtruth":
        assert np.allclose(cfg.objects[1].prior.position, pos["toy"])
    else:
        assert cfg.objects[0].prior.type == prior


def _rec(success, length, plan, total):
    return {"success": success, "path_length_m": length, "planning_time_s": plan, "total_time_s": total,
            "steps": 3, "false_finds": 0}


def test_summarize_and_table():
    recs = [_rec(True, 1.0, 2.0, 10.0), _rec(False, 3.0, 4.0, 30.0)]
    s = summarize(recs)
    assert s["n"] == 2 and s["success_rate"] == 0.5
    assert s["path_length_m"] == (2.0, pytest.approx(np.sqrt(2)))
    lo, hi = s["success_ci95"]
    assert 0 < lo < 0.5 < hi < 1
    t = format_table([("row a", recs)])
    assert "row a" in t and "50%" in t and "20.00" in t


def test_thesis_markdown_and_section(tmp_path):
    from genmos.bench.thesis import markdown_table, write_section

    recs = [_rec(True, 1.0, 2.0, 10.0)] * 3
    md = markdown_table("two-tables", [("occupancy-32", "Occupancy (0.001 m^3)", recs)])
    assert "| Occupancy (0.001 m^3), POUCT | 3 | 1.00 ± 0.00 | 2.00 ± 0.00 | 10.00 ± 0.00 | 100% [" in md
    assert "3.22, 7.42, 64.12, 100%" in md
    doc = tmp_path / "b.md"
    doc.write_text("# B\n\n## Octree\n\nkeep\n\n## Thesis table (`genmos bench thesis --trials 20`)\n\nold\n\n## Later\n\nalso\n")
    write_section(doc, "NEW")
    text = doc.read_text()
    assert "old" not in text and "NEW" in text and "keep" in text and "## Later\n\nalso" in text
    write_section(doc, "NEWER")
    assert doc.read_text().count("## Thesis table") == 1 and "NEWER" in doc.read_text()


def test_picture_writes_png(tmp_path):
    from genmos.sim import geometry as geo
    from genmos.sim.picture import Snapshot, draw_demo

    scene = load_scene(REPO / "scenes" / "small-room.yaml")
    pos = place_objects(scene, 0)
    keys = np.argwhere(np.ones((16, 16, 12), dtype=bool))
    centers = scene.region_min + (keys + 0.5) * 0.1
    probs = np.exp(-np.sum((centers - pos["cup"]) ** 2, axis=1))
    traj = np.array([[*p, *geo.look_at_quat(p, [0, 0, 0.5])] for p in ([-0.7, 0, 0.9], [0.5, 0.5, 1.0])])
    snap = Snapshot("t", {"cup": (centers, 0.1, probs / probs.sum())}, np.array([[0, 0, 1.0], [0.5, 0.5, 1]]),
                    np.array([[0, 1]]), traj)
    out = draw_demo(tmp_path / "d.png", scene, pos, [snap, snap], {"cup": 2}, "summary")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20000


def test_config_override_keeps_file_and_sets_groundtruth(tmp_path):
    from genmos.sim.trial import TrialSpec, _config_for

    scene = load_scene(REPO / "scenes" / "small-room.yaml")
    pos = place_objects(scene, 0)
    base = agent_config_yaml(scene, pos, prior="uniform")
    text = _config_for(scene, pos, TrialSpec(prior="groundtruth", config_yaml=base, planner="random"), seed=9)
    cfg = yaml.safe_load(text)
    assert cfg["seed"] == 9 and cfg["planner"]["type"] == "random"
    assert cfg["objects"][0]["prior"] == {"type": "groundtruth", "position": [float(x) for x in pos["cup"]]}


def test_bench_thesis_rerenders_from_json(tmp_path, capsys):
    import json

    from genmos.cli import main

    lines = []
    for row, total in (("occupancy-32", 20.0), ("greedy", 40.0), ("random", 60.0)):
        for seed in (0, 1):
            lines.append({"scene": "two-tables", "planner": "pouct", "prior": "occupancy", "seed": seed,
                          "success": True, "found": ["cup", "toy"], "num_objects": 2, "false_finds": 0,
                          "steps": 4, "path_length_m": 2.0, "planning_time_s": 1.0, "total_time_s": total,
                          "row": row})
    src = tmp_path / "t.jsonl"
    src.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    doc = tmp_path / "b.md"
    doc.write_text("# B\n\n## Thesis table (`genmos bench thesis --trials 20`)\n\nold\n")
    assert main(["bench", "thesis", "--from-json", str(src), "--doc", str(doc)]) == 0
    text = doc.read_text()
    assert "`genmos bench thesis --trials 2`" in text and "seeds 0..1" in text and "old" not in text
    assert ("**two-tables** (targets placed on a surface (the scene's placement); detector: true positive 0.9, "
            "occlusion-aware)") in text
    assert "| Occupancy (0.001 m^3), POUCT | 2 | 2.00 ± 0.00 | 1.00 ± 0.00 | 20.00 ± 0.00 | 100% [" in text
    assert "mean total 20.0 s (<= 64 s): met; POUCT ahead of Greedy (100%, 40.0 s): yes" in text


def test_config_override_prior_is_applied_or_kept(tmp_path):
    from genmos.sim.trial import TrialSpec, _config_for, config_prior

    scene = load_scene(REPO / "scenes" / "small-room.yaml")
    pos = place_objects(scene, 0)
    base = agent_config_yaml(scene, pos, prior="occupancy")
    assert config_prior(base) == "occupancy"
    # an explicit prior replaces the file's priors, so the record's "prior" is what the agent used
    text = _config_for(scene, pos, TrialSpec(prior="uniform", config_yaml=base), seed=1)
    cfg = yaml.safe_load(text)
    assert [o["prior"] for o in cfg["objects"]] == [{"type": "uniform"}] * 2
    assert cfg["search_region"]["prior_from_occupancy"] is False and config_prior(text) == "uniform"
    load_agent_config(text)
    # no prior: the file's priors stay, and are named from the file
    kept = _config_for(scene, pos, TrialSpec(prior=None, config_yaml=base), seed=1)
    assert [o["prior"] for o in yaml.safe_load(kept)["objects"]] == [{"type": "occupancy"}] * 2
    mixed = yaml.safe_load(base)
    mixed["objects"][0]["prior"] = None
    mixed["search_region"]["prior_from_occupancy"] = False
    assert config_prior(yaml.safe_dump(mixed)) == "mixed"


def test_sim_cli_config_prior_is_recorded(tmp_path):
    from genmos.cli import main

    scene = load_scene(REPO / "scenes" / "small-room.yaml")
    cfg = tmp_path / "agent.yaml"
    cfg.write_text(agent_config_yaml(scene, None, prior="uniform"))
    out = tmp_path / "t.jsonl"
    assert main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), "--config", str(cfg), "--planner",
                 "greedy", "--json", str(out), "--quiet"]) == 0
    import json

    (rec,) = [json.loads(x) for x in out.read_text().splitlines()]
    assert rec["prior"] == "uniform" and rec["planner"] == "greedy"


@pytest.mark.parametrize("flag, value", [("--trials", "0"), ("--res", "-0.1"), ("--max-steps", "0"),
                                         ("--num-sims", "-5"), ("--planning-time", "0"), ("--trials", "two")])
def test_sim_cli_rejects_bad_numbers(flag, value, capsys):
    from genmos.cli import main

    with pytest.raises(SystemExit) as e:
        main(["sim", "--scene", str(REPO / "scenes" / "small-room.yaml"), flag, value])
    assert e.value.code == 2 and flag in capsys.readouterr().err


def test_thesis_bench_runs_uniform_placement_first_and_keeps_the_surface_table():
    from genmos.bench.thesis import markdown_table, placements_of

    two = load_scene(REPO / "scenes" / "two-tables.yaml")
    assert placements_of(two, ["free", "surface"]) == ["free", "surface"]
    assert placements_of(two, ["surface"]) == ["surface"]
    small = load_scene(REPO / "scenes" / "small-room.yaml")  # fixed positions: run as recorded
    assert placements_of(small, ["free", "surface"]) == ["scene"]
    recs = [_rec(True, 1.0, 2.0, 40.0)] * 2
    free = markdown_table("two-tables", [("occupancy-32", "Occupancy (0.001 m^3)", recs)], limit_s=32.0)
    assert "mean total 40.0 s (<= 32 s): NOT met" in free
    surface = markdown_table("two-tables", [("occupancy-32", "Occupancy (0.001 m^3)", recs)], limit_s=64.0)
    assert "(<= 64 s): met" in surface


def test_bench_thesis_in_worker_processes(tmp_path, sim_server, capsys):
    import json

    from genmos.cli import main

    out = tmp_path / "t.jsonl"
    assert main(["bench", "thesis", "--trials", "2", "--rows", "greedy,random", "--scene",
                 str(REPO / "scenes" / "small-room.yaml"), "--jobs", "2", "--server", sim_server[1],
                 "--json", str(out), "--no-doc", "--quiet", "--max-steps", "20"]) == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    trials = [r for r in lines if r.get("type") != "summary"]
    assert sorted((r["row"], r["seed"]) for r in trials) == [("greedy", 0), ("greedy", 1), ("random", 0), ("random", 1)]
    assert {r["placement"] for r in trials} == {"scene"} and {r["planner"] for r in trials} == {"greedy", "random"}
    summaries = [r for r in lines if r.get("type") == "summary"]
    assert [(r["row"], r["n"]) for r in summaries] == [("random", 2), ("greedy", 2)]  # ROWS order
    assert "**small-room** (the scene's recorded placements" in capsys.readouterr().out
