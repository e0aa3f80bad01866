"""Item 5: CreateAgent refuses every config that would fail later; every config it accepts works."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from server_scene import scene_cloud

from genmos.client import errors as CE
from genmos.client.types import Detection, Pose

BASE = "objects: [{id: cup}]\n"


@pytest.mark.parametrize(
    "text, key",
    [
        ("search_region: {res: 1e-300}", "search_region.res"),
        ("search_region: {center: [1e308, 0, 0]}", "center"),
        ("search_region: {center: [1e7, 0, 0]}", "center"),
        ("reward: {r_find_correct: 1e308}", "reward.r_find_correct"),
        ("reward: {step_cost: 1e308}", "reward.step_cost"),
        ("objects: [{id: cup, prior: {type: occupancy, weight: 1e308}}]", "weight"),
        ("objects: [{id: cup, prior: {type: boxes, boxes: [{center: [0, 0, 0], size: [1, 1, 1], weight: 1e308}]}}]",
         "weight"),
        ("objects: [{id: cup, size: -0.1}]", "objects.0.size"),
        ("objects: [{id: cup, size: [0.1, 0, 0.1]}]", "objects.0.size"),
        ("search_region: {rotation: [0, 0, 0.5, 0.5]}", "unit quaternion"),
        ("search_region: {center: [0, 0, 1]}\nobjects: [{id: cup, prior: {type: groundtruth, position: [5, 0, 1]}}]",
         "outside the search region"),
        ("search_region: {res: 0.1, region_size: [0.04, 3, 3]}", "holds no ground cell"),
        ("search_region: {octree_size: '16'}", "got '16', a str"),
        ("planner: {num_sims: '50'}", "planner.num_sims"),
        ("detectors: {cup: {alpha: 1e300}}", "detectors.cup.alpha"),
        ("view_graph: {reach_min: [-1e9, 0, 0], reach_max: [1, 1, 1]}", "reach_min"),
        ("objects: [{id: 'cup\\nforged'}]", "object id must be"),
        ("seed: 1.5", "seed"),
        ("search_region: {prior_from_occupancy: 1}", "prior_from_occupancy"),
        ("search_region: {octree_size: 128, res: 0.001, inflation: 0.1}", "inflation / res must be <= 512"),
    ],
)
def test_configs_that_would_fail_later_are_refused(client, text, key):
    doc = yaml.safe_load(BASE)
    doc.update(yaml.safe_load(text))
    with pytest.raises(CE.InvalidArgumentError) as e:
        client.create_agent("cfg", yaml.safe_dump(doc) if "'16'" not in text and "'50'" not in text else
                            BASE + text + "\n")
    assert key in e.value.details and "\n" not in e.value.details
    with pytest.raises(CE.NotFoundError):
        client.get_robot_belief("cfg")


def test_camera_centered_region_is_checked_at_the_first_region(client):
    client.create_agent("cam", BASE + "search_region: {center: null}\n")
    with pytest.raises(CE.InvalidArgumentError, match="search_region.center"):
        client.update_search_region("cam", scene_cloud(), Pose((2e5, 0.0, 1.0)))
    gt = BASE.replace("{id: cup}", "{id: cup, prior: {type: groundtruth, position: [0.0, 0.0, 1.0]}}")
    client.create_agent("gt", gt)
    with pytest.raises(CE.InvalidArgumentError, match="outside the search region"):
        client.update_search_region("gt", scene_cloud(), Pose((50.0, 0.0, 1.0)))
    for rid in ("cam", "gt"):  # nothing was built
        with pytest.raises(CE.FailedPreconditionError):
            client.get_robot_belief(rid)
    assert client.update_search_region("gt", scene_cloud(), Pose((0.5, 0.0, 1.0))).created


def _use(client, rid: str, yaml_text: str, center) -> None:
    """Build, observe, plan, report and query an agent; every call must succeed."""
    c = np.asarray(center, dtype=float)
    client.create_agent(rid, yaml_text)
    cloud = scene_cloud().astype(np.float64) * 0.05 + c
    pose = Pose(tuple(c + [0.01, 0.0, 0.0]))
    assert client.update_search_region(rid, cloud.astype(np.float32), pose).created
    client.create_planner(rid)
    client.process_observation(rid, pose, [Detection("o0", 0.9)])
    action = client.plan_action(rid)
    client.process_observation(rid, pose, action_id=action.action_id)
    for b in client.get_object_beliefs(rid, top_k=5).values():
        assert np.all(np.isfinite(b.probs)) and np.all(b.probs >= 0) and len(b.probs) > 0
    client.get_robot_belief(rid)
    client.delete_agent(rid)


def test_configs_at_the_bounds_are_usable(client):
    for i, cfg in enumerate([
        {"search_region": {"octree_size": 8, "res": 0.001, "center": [1e4, -1e4, 1e4], "region_size": [0.008] * 3, "inflation": 0.005}},
        {"search_region": {"octree_size": 128, "res": 10.0, "center": [-1e4, 1e4, -1e4], "region_size": [1000.0] * 3,
                           "rotation": [0.0, 0.0, 0.38268, 0.9243]},
         "reward": {"r_find_correct": 1e6, "r_find_wrong": -1e6, "step_cost": 1e6, "cost_per_s": 1e6},
         "motion": {"linear_speed": 100.0, "angular_speed": 1e-3},
         "planner": {"exploration_const": 1e6}},
    ]):
        center = cfg["search_region"]["center"]
        objects = [{"id": "o0", "prior": {"type": "occupancy", "weight": 1e6, "level": 7}},
                   {"id": "o1", "size": [1000.0, 0.001, 1.0],
                    "prior": {"type": "boxes", "boxes": [{"center": center, "size": [2e4] * 3, "weight": 1e6}]}},
                   {"id": "o2", "prior": {"type": "groundtruth", "position": center}}]
        doc = {**cfg, "objects": objects, "view_graph": {"num_nodes": 3, "num_candidates": 30},
               "detectors": {"o0": {"alpha": 1e9, "beta": 1e9}, "o1": {"true_positive": 1.0, "false_positive": 0.0}}}
        doc.setdefault("planner", {}).update(num_sims=10, max_depth=3)
        _use(client, f"edge{i}", yaml.safe_dump(doc), center)


finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def configs(draw):
    S = draw(st.sampled_from([4, 8, 16]))
    res = draw(st.sampled_from([0.001, 0.03, 0.2, 10.0]))
    center = [draw(st.floats(-1e4, 1e4)) for _ in range(3)]
    q = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
    q = q / np.linalg.norm(q) if np.linalg.norm(q) > 0.1 else np.array([0.0, 0.0, 0.0, 1.0])
    size = [draw(st.floats(res, S * res * 1.5)) for _ in range(3)]
    prior = draw(st.sampled_from(["none", "uniform", "occupancy", "boxes", "groundtruth"]))
    obj = {"id": "o0", "size": draw(st.floats(1e-3, 1e3))}
    if prior == "occupancy":
        obj["prior"] = {"type": "occupancy", "weight": draw(st.floats(1e-6, 1e6)), "level": draw(st.integers(0, 7))}
    elif prior == "boxes":
        obj["prior"] = {"type": "boxes", "boxes": [{"center": center, "size": [draw(st.floats(1e-3, 2e4))] * 3,
                                                    "weight": draw(st.floats(1e-6, 1e6))}]}
    elif prior == "groundtruth":
        obj["prior"] = {"type": "groundtruth", "position": center}
    elif prior == "uniform":
        obj["prior"] = {"type": "uniform"}
    near = draw(st.floats(0, 5))
    det = {"fov_deg": draw(st.floats(1, 179)), "aspect": draw(st.floats(0.1, 10)), "near": near,
           "far": near + draw(st.floats(0.01, 100))}
    if draw(st.booleans()):
        det.update(alpha=draw(st.floats(0, 1e9)), beta=draw(st.floats(0, 1e9)))
    return {
        "search_region": {"octree_size": S, "res": res, "center": center, "rotation": q.tolist(),
                          "region_size": size, "inflation": draw(st.floats(0, 4)) * res},
        "objects": [obj, {"id": "o1"}],
        "detectors": {"o0": det},
        "view_graph": {"num_nodes": draw(st.integers(1, 4)), "num_candidates": 20, "sep": draw(st.floats(0, 10))},
        "reward": {"r_find_correct": draw(st.floats(1e-6, 1e6)), "r_find_wrong": -draw(st.floats(1e-6, 1e6)),
                   "step_cost": draw(st.floats(0, 1e6)), "cost_per_s": draw(st.floats(0, 1e6))},
        "planner": {"type": draw(st.sampled_from(["pouct", "greedy", "random"])), "num_sims": 8, "max_depth": 3,
                    "discount": draw(st.floats(0.01, 1)), "exploration_const": draw(st.floats(0, 1e6))},
    }


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cfg=configs())
def test_every_accepted_config_builds_plans_and_answers(client, cfg):
    text = yaml.safe_dump(cfg)
    try:
        client.create_agent("any", text)
    except CE.InvalidArgumentError:  # refused up front is fine (e.g. a region with no cell)
        return
    client.delete_agent("any")
    assert math.isfinite(cfg["search_region"]["res"])
    _use(client, "any", text, cfg["search_region"]["center"])
