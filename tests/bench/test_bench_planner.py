"""``genmos bench planner --json`` on small settings: the documented fields, each sane against the
settings given (simulation counts, node counts, positive times), and its bad flags."""

from __future__ import annotations

import json

import pytest

from genmos.cli import main

FIELDS = ["sims_per_s", "plan_ms", "plan_adaptive_ms", "adaptive_sims", "mr_plan_ms", "views_ms", "graph_ms",
          "vis_ms", "max_depth_reached", "num_nodes", "clock"]


@pytest.mark.parametrize("clock", ["wall", "cpu"])
def test_bench_planner_json_fields_are_present_and_sane(clock, capsys):
    argv = ["bench", "planner", "--json", "--scenes", "two-tables", "--repeats", "1", "--planning-time", "0.05",
            "--num-sims", "10", "--clock", clock]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["two-tables"] and sorted(out["two-tables"]) == ["occupancy", "uniform"]
    for prior, fig in out["two-tables"].items():
        assert list(fig) == FIELDS, prior
        for k in ("sims_per_s", "plan_ms", "plan_adaptive_ms", "mr_plan_ms", "views_ms", "graph_ms", "vis_ms"):
            assert isinstance(fig[k], float) and fig[k] > 0, (prior, k, fig[k])
        assert 1 <= fig["adaptive_sims"] <= 100  # at most 10 x --num-sims
        assert 2 <= fig["num_nodes"] <= 11  # the robot's node + at most view_graph.num_nodes (10)
        assert fig["max_depth_reached"] >= 1
        assert fig["clock"] == clock


@pytest.mark.parametrize("flags", [["--repeats", "0"], ["--num-sims", "0"], ["--planning-time", "0"],
                                   ["--scenes", "nowhere"], ["--clock", "sundial"]])
def test_bench_planner_refuses_bad_flags(flags, capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench", "planner", *flags])
    assert e.value.code not in (0, None)
