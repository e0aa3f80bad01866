"""SearchAgent: construction, validation (a rejected call changes nothing), updates and reports."""

from __future__ import annotations

import numpy as np
import pytest
from planner_helpers import (
    box_cloud,
    make_agent,
    true_detections,
    two_tables_config,
    two_tables_start,
)

from genmos.config import PlannerConfig, load_agent_config
from genmos.errors import (
    InvalidInputError,
    InvalidPointCloudError,
    InvalidPoseError,
    UnknownObjectError,
)
from genmos.octree.observation import Detection
from genmos.planner.agent import PlannedMove, SearchAgent, look_pose

BOOK = (0.8, 0.7, 0.8)


@pytest.fixture()
def agent():
    return make_agent(two_tables_config("occupancy"))


def _snapshot(agent):
    return {oid: b.to_bytes() for oid, b in agent.beliefs.items()}, list(agent.found), agent.camera_pose7


def test_construction_and_reports(agent):
    assert agent.object_ids == ["cup", "book"] and agent.found == [] and not agent.done
    assert not agent.has_planner
    rs = agent.robot_state()
    np.testing.assert_allclose(rs.camera_pose7, two_tables_start())
    assert rs.graph_nodes_world.shape == (11, 3) and rs.graph_edges.shape[1] == 2
    beliefs = agent.object_beliefs(top_k=5, level=1)
    assert set(beliefs) == {"cup", "book"}
    bv = beliefs["cup"]
    assert bv.centers_world.shape == (5, 3) and bv.edge_m == pytest.approx(0.2)
    assert np.all(np.diff(bv.probs) <= 0)
    allv = agent.object_beliefs(["book"])["book"]
    assert allv.probs.sum() == pytest.approx(1.0)
    assert len(agent.object_beliefs(threshold=1.0)["cup"].probs) == 0
    with pytest.raises(InvalidInputError):
        agent.object_beliefs(threshold=1.1)


def test_region_center_defaults_to_the_camera():
    cfg = two_tables_config("uniform")
    cfg["search_region"]["center"] = None
    a = make_agent(cfg)
    np.testing.assert_allclose(a.region.center, two_tables_start()[:3])


@pytest.mark.parametrize(
    "pose,err",
    [
        ([0, 0, 1, 0, 0, 0, 2.0], InvalidPoseError),
        ([np.nan, 0, 1, 0, 0, 0, 1.0], InvalidPoseError),
        ([0, 0, 1], InvalidPoseError),
    ],
)
def test_bad_pose_is_rejected_without_change(agent, pose, err):
    before = _snapshot(agent)
    with pytest.raises(err):
        agent.update(pose, [])
    after = _snapshot(agent)
    assert before[0] == after[0] and before[1] == after[1]
    np.testing.assert_array_equal(before[2], after[2])


def test_bad_detections_and_found_ids_are_rejected_without_change(agent):
    before = _snapshot(agent)
    pose = agent.camera_pose7
    with pytest.raises(UnknownObjectError):
        agent.update(pose, [Detection("cup"), Detection("spoon")])
    with pytest.raises(UnknownObjectError):
        agent.update(pose, [], objects_found=["spoon"])
    with pytest.raises(InvalidInputError):
        agent.update(pose, ["cup"])
    with pytest.raises(InvalidInputError):
        agent.update(pose, [Detection("cup", box_center=(0, 0, 1))])  # box without size
    with pytest.raises(InvalidInputError):
        agent.update(pose, [], action="move-1")
    with pytest.raises(UnknownObjectError):
        agent.object_beliefs(["spoon"])
    with pytest.raises(InvalidInputError):
        agent.object_beliefs(level=9)
    after = _snapshot(agent)
    assert before[0] == after[0] and before[1] == after[1]


def test_bad_inputs_to_constructor_and_region():
    cfg = load_agent_config(two_tables_config("uniform"))
    with pytest.raises(InvalidPointCloudError):
        SearchAgent(cfg, np.zeros((0, 3)), two_tables_start())
    with pytest.raises(InvalidPointCloudError):
        SearchAgent(cfg, np.zeros((5, 2)), two_tables_start())
    with pytest.raises(InvalidPoseError):
        SearchAgent(cfg, box_cloud([((0, 0, 0), (1, 1, 0.1))]), [0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(InvalidInputError):
        SearchAgent(two_tables_config("uniform"), box_cloud([((0, 0, 0), (1, 1, 0.1))]), two_tables_start())
    a = make_agent(two_tables_config("uniform"))
    v = a.occupancy.version
    with pytest.raises(InvalidPointCloudError):
        a.update_region(np.full((4, 3), np.nan))
    assert a.occupancy.version == v
    assert a.update_region(box_cloud([((0.5, 0.5, 1.5), (0.7, 0.7, 1.7))])) > 0
    assert a.occupancy.version > v


def test_update_with_detection_concentrates_belief_and_marks_found(agent):
    pose = look_pose(np.array([0.8, -0.8, 1.2]), BOOK)
    dets = true_detections(agent, {"book": BOOK}, pose)
    assert dets
    s = agent.update(pose, dets)
    assert s.num_labeled["book"] > 0 and s.num_labeled["cup"] == 0
    assert s.num_visible == s.visible_world.shape[0] > 0
    top = agent.object_beliefs(["book"], top_k=1)["book"]
    assert np.linalg.norm(top.centers_world[0] - np.asarray(BOOK)) < 0.2
    assert top.probs[0] > 0.05
    # negative information: the cup's belief in the visible voxels drops
    keys, _ = agent.region.world_to_grid(s.visible_world)
    assert agent.beliefs["cup"].prob(keys).sum() < 0.05
    agent.update(pose, [], objects_found=["book"])
    assert agent.found == ["book"] and not agent.done
    agent.update(pose, [], objects_found=["cup"])
    assert agent.done and agent.found == ["cup", "book"]


def test_planned_move_pose_looks_at_belief(agent):
    agent.set_planner(PlannerConfig(num_sims=50))
    p = agent.plan()
    assert isinstance(p, PlannedMove)  # nothing seen yet: Find is never worth it
    q = p.camera_pose7[3:]
    x, y, z, w = q
    fwd = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])
    left = np.array([2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)])
    assert abs(left[2]) < 1e-9  # level camera
    assert abs(np.linalg.norm(fwd) - 1) < 1e-9
    # the pose looks toward belief mass of an unfound object
    cams = agent.cameras["cup"]
    keys, _ = agent.region.world_to_grid(agent.region.grid_to_world(np.argwhere(agent.region.region_mask())))
    centers = agent.region.grid_to_world(keys)
    inside = cams.in_frustum_world(centers, p.camera_pose7)
    mass = sum(agent.beliefs[o].prob(keys[inside]).sum() for o in agent.object_ids)
    assert mass > 0.05


@pytest.mark.parametrize("occlusion", [True, False])
def test_detector_occlusion_setting(occlusion):
    cfg = two_tables_config("uniform")
    cfg["detectors"] = {"cup": {"occlusion": occlusion}, "book": {"occlusion": occlusion}}
    hidden = (-0.4, -0.8, 0.3)  # behind the separating board, seen from x = 0.8
    start = np.array([0.8, -0.8, 1.0])
    pose = look_pose(start, hidden)
    a = make_agent(cfg, pose=pose)
    key = a.region.world_to_grid(np.array([hidden]))[0]
    before = a.beliefs["cup"].prob(key)[0]
    s = a.update(pose, [])  # nothing detected: the hidden cell is FREE only if it counts as seen
    assert s.num_visible > 0
    after = a.beliefs["cup"].prob(key)[0]
    assert (after < before) == (not occlusion)
    a.set_planner(PlannerConfig(num_sims=10))
    a.prepare_planning()
    cell = int(a.problem.flat(key)[0])
    assert bool(a.problem.visibility[0][cell]) == (not occlusion)


def test_box_detection_proves_visibility_for_planning():
    # A box detection behind the board (occluded in the occupancy model) labels its voxels and
    # makes them visible from the robot's node in the planning model, so Find can succeed there.
    cfg = two_tables_config("uniform")
    hidden = (-0.4, -0.8, 0.3)
    start = np.array([0.8, -0.8, 1.0])
    pose = look_pose(start, hidden)
    a = make_agent(cfg, pose=pose)
    a.set_planner(PlannerConfig(num_sims=10))
    a.prepare_planning()
    cell = int(a.problem.flat(a.region.world_to_grid(np.array([hidden]))[0])[0])
    assert not a.problem.visibility[a.robot_node][cell]
    s = a.update(pose, [Detection("cup", box_center=hidden, box_size=(0.1, 0.1, 0.1))])
    assert s.num_labeled["cup"] > 0
    a.prepare_planning()
    assert a.problem.visibility[a.robot_node][cell]
    assert a.beliefs["cup"].prob(a.region.world_to_grid(np.array([hidden]))[0])[0] > 0.1




def test_planning_visibility_follows_a_region_update_even_after_a_detection():
    # update_region adds an occluder; the next update's detection refreshes the agent's visibility
    # cache for the new occupancy. The planning model must not keep the pre-update visibility.
    from genmos.octree._checks import quat_to_matrix
    from genmos.planner.view_graph import node_visibility

    a = make_agent(two_tables_config("uniform"))
    a.set_planner(PlannerConfig(num_sims=10))
    a.prepare_planning()
    pose = a.camera_pose7
    R = quat_to_matrix(pose[3:])
    g = np.arange(-0.15, 0.15, 0.03)
    board = np.array([pose[:3] + 1.0 * R[:, 0] + u * R[:, 1] + v * R[:, 2] for u in g for v in g])
    assert a.occupancy.is_free(a.graph.positions_world).all()
    a.update_region(board)
    assert a.occupancy.is_free(a.graph.positions_world).all()  # the graph itself stays valid
    a.update(pose, [Detection("cup", box_center=tuple(pose[:3] + 0.5 * R[:, 0]), box_size=(0.1, 0.1, 0.1))])
    a.prepare_planning()
    far = max(c.far for c in a.cameras.values())
    stale = 0
    for n, pos in enumerate(a.graph.positions_world):
        fresh = np.frombuffer(node_visibility(a.region, a.occupancy, pos, far), dtype=np.uint8)
        used = np.frombuffer(a.problem.visibility[n], dtype=np.uint8)
        stale += int((used > fresh).sum())
    assert stale == 0


def test_far_away_pose_is_rejected_and_changes_nothing():
    cfg = two_tables_config("uniform")
    a = make_agent(cfg)
    before = a.beliefs["cup"].prob_grid(0).copy()
    pose = np.array([1e300, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    with pytest.raises(InvalidPoseError, match="wrong units"):
        a.update(pose, [])
    np.testing.assert_array_equal(a.beliefs["cup"].prob_grid(0), before)
