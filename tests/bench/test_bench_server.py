"""``genmos bench server --json`` on small settings (in-process server on 127.0.0.1 port 0): the
documented fields, each consistent with the settings given."""

from __future__ import annotations

import json

from genmos.bench.server import TARGETS
from genmos.cli import main


def test_bench_server_json_fields_are_present_and_sane(capsys):
    argv = ["bench", "server", "--json", "--points", "2000", "--repeats", "2", "--plan-repeats", "2",
            "--num-sims", "10", "--no-recording"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert sorted(out) == sorted([
        "update_region_ms", "process_observation_ms", "plan_action_ms", "get_beliefs_ms", "first_region_ms",
        "core_update_region_ms", "core_process_observation_ms", "plan_num_sims", "points", "octree_size",
        "repeats", "targets", "meets_targets", "address"])
    for k in ("update_region_ms", "process_observation_ms", "plan_action_ms", "get_beliefs_ms", "first_region_ms",
              "core_update_region_ms", "core_process_observation_ms"):
        assert isinstance(out[k], float) and out[k] > 0, (k, out[k])
    assert 1 <= out["plan_num_sims"] <= 10
    assert (out["points"], out["repeats"], out["octree_size"]) == (2000, 2, 32)
    assert out["targets"] == TARGETS
    assert out["meets_targets"] == (out["update_region_ms"] <= TARGETS["update_region_ms"]
                                    and out["process_observation_ms"] <= TARGETS["process_observation_ms"])
    assert out["address"] == "in-process 127.0.0.1"
