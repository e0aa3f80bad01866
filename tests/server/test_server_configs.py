"""Every file in configs/ validates against the agent config schema."""

from pathlib import Path

import pytest

from genmos.client.runner import split_config
from genmos.config import load_agent_config

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "configs").glob("*.yaml"))


def test_the_expected_configs_exist():
    assert {p.stem for p in CONFIGS} >= {"thesis", "spot", "movo", "ur5e"}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_loads(path):
    agent_yaml, _ = split_config(path.read_text(), path.stem)  # a robot config carries its client's section
    cfg = load_agent_config(agent_yaml)
    sr = cfg.search_region
    assert sr.octree_size * sr.res >= max(sr.region_size) - 1e-9, "the octree cube covers the region"
    for o in cfg.objects:
        det = cfg.detector(o.id)
        assert det.far > det.near


def test_thesis_config_matches_the_thesis():
    cfg = load_agent_config((CONFIGS[0].parent / "thesis.yaml").read_text())
    assert cfg.search_region.octree_size == 32 and cfg.search_region.res == 0.1
    assert cfg.search_region.region_size == (3.2, 3.2, 2.4)
    assert cfg.view_graph.num_nodes == 10 and cfg.view_graph.sep == 0.4
    assert cfg.planner.type == "pouct"
    det = cfg.detector(cfg.objects[0].id)
    assert (det.fov_deg, det.near, det.far) == (60, 0.2, 2.0)
