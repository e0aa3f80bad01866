"""Agent config schema: defaults, validation errors that name the key."""

import pytest

from genmos.config import (
    AgentConfig,
    DetectorConfig,
    PlannerConfig,
    load_agent_config,
    load_planner_config,
)
from genmos.errors import InvalidConfigError

MINIMAL = "objects:\n  - id: cup\n"


def test_minimal_config_gets_thesis_defaults():
    cfg = load_agent_config(MINIMAL)
    assert isinstance(cfg, AgentConfig)
    assert cfg.search_region.octree_size == 32
    assert cfg.search_region.res == pytest.approx(0.1)
    assert cfg.search_region.region_size == (3.2, 3.2, 2.4)
    assert cfg.view_graph.num_nodes == 10
    assert cfg.planner.type == "pouct"
    det = cfg.detector("cup")
    assert (det.fov_deg, det.near, det.far) == (60.0, 0.2, 2.0)


@pytest.mark.parametrize(
    "text, key",
    [
        ("objects: [{id: cup}]\nsearch_region: {octree_size: 24}\n", "search_region.octree_size"),
        ("objects: [{id: cup}]\nsearch_region: {octree_size: 256}\n", "search_region.octree_size"),
        ("objects: [{id: cup}]\nbogus: 1\n", "bogus: unknown key"),
        ("objects: [{id: cup}]\nsearch_region: {resolution: 0.1}\n", "search_region.resolution: unknown key"),
        ("objects: [{id: cup}]\nsearch_region: {res: -1}\n", "search_region.res"),
        ("objects: [{id: cup}, {id: cup}]\n", "unique"),
        ("objects: [{id: cup}]\ndetectors: {book: {}}\n", "unknown object ids"),
        ("objects: [{id: cup}]\ndetectors: {cup: {near: 2.0, far: 1.0}}\n", "far"),
        ("objects: []\n", "objects"),
        ("objects: [{id: cup, prior: {type: sideways}}]\n", "objects.0.prior"),
        ("objects: [{id: cup}]\nview_graph: {min_degree: 5, max_degree: 2}\n", "min_degree"),
        ("objects: [{id: cup}]\nplanner: {type: astar}\n", "planner.type"),
    ],
)
def test_bad_configs_name_the_key(text, key):
    with pytest.raises(InvalidConfigError) as e:
        load_agent_config(text)
    assert key in str(e.value)


def test_malformed_yaml_and_non_mapping():
    with pytest.raises(InvalidConfigError, match="not valid YAML"):
        load_agent_config("objects: [unclosed\n")
    with pytest.raises(InvalidConfigError, match="mapping"):
        load_agent_config("- just\n- a list\n")


def test_priors_parse_by_type():
    cfg = load_agent_config(
        """
objects:
  - {id: a, prior: {type: uniform}}
  - {id: b, prior: {type: occupancy, level: 1}}
  - {id: c, prior: {type: boxes, boxes: [{center: [0, 0, 0], size: [1, 1, 1], weight: 5}]}}
  - {id: d, prior: {type: groundtruth, position: [0.1, 0.2, 0.3]}}
"""
    )
    assert [o.prior.type for o in cfg.objects] == ["uniform", "occupancy", "boxes", "groundtruth"]
    assert cfg.objects[1].prior.level == 1
    assert cfg.objects[2].prior.boxes[0].weight == 5


def test_detector_likelihoods_from_rates():
    alpha, beta = DetectorConfig(true_positive=0.9, false_positive=0.1).likelihoods()
    assert alpha == pytest.approx(9.0)
    assert beta == pytest.approx(0.1 / 0.9)
    alpha, beta = DetectorConfig(true_positive=1.0, false_positive=0.0).likelihoods()
    assert alpha == pytest.approx(1e5) and beta == 0.0
    assert DetectorConfig(alpha=50.0, beta=0.5).likelihoods() == (50.0, 0.5)
    with pytest.raises(ValueError):
        DetectorConfig(alpha=1.0, true_positive=0.5)


def test_planner_overrides_validate():
    base = PlannerConfig()
    cfg = load_planner_config(base, {"type": "greedy", "num_sims": 50})
    assert cfg.type == "greedy" and cfg.num_sims == 50 and cfg.max_depth == base.max_depth
    with pytest.raises(InvalidConfigError, match="planner config.*discount"):
        load_planner_config(base, {"discount": 2.0})
    with pytest.raises(InvalidConfigError, match="unknown key"):
        load_planner_config(base, {"warp": 9})


@pytest.mark.parametrize(
    "data, key",
    [
        ({"search_region": {"center": [float("nan"), 0.0, 0.0]}}, "search_region.center"),
        ({"view_graph": {"reach_min": [float("nan"), 0, 0], "reach_max": [1, 1, 1]}}, "view_graph.reach_min"),
        ({"reward": {"step_cost": float("inf")}}, "reward.step_cost"),
        ({"detectors": {"a": {"far": float("inf")}}}, "detectors.a.far"),
        ({"objects": [{"id": "a", "prior": {"type": "groundtruth", "position": [0, float("nan"), 0]}}]},
         "objects.0.prior.groundtruth.position"),
    ],
)
def test_nan_and_inf_values_are_rejected_naming_the_key(data, key):
    with pytest.raises(InvalidConfigError, match=key.replace(".", r"\.")):
        load_agent_config({"objects": [{"id": "a"}], **data})


def test_duplicate_keys_are_an_error_naming_the_key():
    with pytest.raises(InvalidConfigError, match="duplicate key 'res'"):
        load_agent_config("objects: [{id: cup}]\nsearch_region:\n  res: 0.1\n  res: 0.2\n")
    with pytest.raises(InvalidConfigError, match="duplicate key 'objects'"):
        load_agent_config("objects: [{id: cup}]\nobjects: [{id: book}]\n")
