"""Rotated search regions above the octree layer: the poses a SearchAgent sends for its Moves, in
the world frame, for a yawed and a pitched region box (non-square cameras, aspect 1.33)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planner_helpers import TWO_TABLES_BOXES, box_cloud, true_detections
from scipy.spatial.transform import Rotation

from genmos.config import PlannerConfig, load_agent_config
from genmos.planner.agent import PlannedMove, SearchAgent
from genmos.planner.pomdp import View, frustum_mask

TRUTH = {"cup": (-0.8, -0.8, 0.8), "book": (0.8, 0.7, 0.8)}


def _quat_about(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    h = math.radians(deg) / 2.0
    return [*(a * math.sin(h)).tolist(), math.cos(h)]


ROTATIONS = {"yaw30": _quat_about((0, 0, 1), 30.0), "pitch17": _quat_about((1, 0, 0), 17.0)}


def _agent(rotation) -> SearchAgent:
    det = {"fov_deg": 60.0, "aspect": 1.33, "near": 0.2, "far": 2.0, "true_positive": 0.9, "false_positive": 0.01}
    cfg = {
        "search_region": {"octree_size": 16, "res": 0.2, "region_size": [3.2, 3.2, 2.4], "center": [0.0, 0.0, 1.2],
                          "rotation": rotation},
        "objects": [{"id": "cup", "size": 0.12}, {"id": "book", "size": 0.12}],
        "detectors": {"cup": det, "book": det},
        "view_graph": {"num_nodes": 6, "sep": 0.4},
        "seed": 3,
    }
    start = np.array([0.8, -0.8, 1.2, 0.0, 0.0, math.sin(3 * math.pi / 8), math.cos(3 * math.pi / 8)])
    agent = SearchAgent(load_agent_config(cfg), box_cloud(TWO_TABLES_BOXES), start)
    agent.set_planner(PlannerConfig(num_sims=150, stop_stable=0, look_directions=2))
    return agent


def _moves(agent: SearchAgent, steps: int = 3) -> list[tuple[PlannedMove, View]]:
    """Plan/execute ``steps`` times with a perfect detector; (move, model view) of every Move."""
    out = []
    pose = agent.camera_pose7
    agent.update(pose, true_detections(agent, TRUTH, pose))
    for _ in range(steps):
        if agent.done:
            break
        a = agent.plan()
        if isinstance(a, PlannedMove):
            out.append((a, agent.problem.views[a.action.node][a.action.look]))
            pose = a.camera_pose7
            agent.update(pose, true_detections(agent, TRUTH, pose), action=a)
        else:
            agent.update(pose, true_detections(agent, TRUTH, pose), objects_found=[], action=a)
    assert out, "the agent planned no Move"
    return out


_CACHE: dict = {}


def _planned(rot):
    if rot not in _CACHE:
        agent = _agent(ROTATIONS[rot])
        _CACHE[rot] = (agent, _moves(agent))
    return _CACHE[rot]


@pytest.mark.parametrize("rot", sorted(ROTATIONS))
def test_moves_are_unit_poses_inside_the_region_box(rot):
    agent, moves = _planned(rot)
    region = agent.region
    half = np.asarray(region.region_size) / 2.0
    for m, _ in moves:
        q = m.camera_pose7[3:]
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-9)
        local = region.R.T @ (m.camera_pose7[:3] - region.center)  # region-box coordinates, m
        assert (np.abs(local) <= half + 1e-9).all(), (rot, local)
        np.testing.assert_allclose(m.camera_pose7[:3], agent.graph.positions_world[m.node_id], atol=1e-12)


@pytest.mark.parametrize("rot", sorted(ROTATIONS))
def test_move_pose_sees_what_the_model_planned(rot):
    """The world pose of a Move, through the octree camera (``FrustumCamera.in_frustum_grid``: its
    own world -> grid conversion), covers exactly the cells the planning model's view covers."""
    agent, moves = _planned(rot)
    region, S = agent.region, agent.region.octree_size
    keys = np.stack(np.meshgrid(*[np.arange(S)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    centres = keys + 0.5
    cam_model = agent._cam_models[0]
    for m, view in moves:
        origin = agent.graph.positions_grid[m.node_id]
        model = frustum_mask(centres - origin, view, cam_model)
        world = agent.cameras["cup"].in_frustum_grid(region, centres, m.camera_pose7)
        assert model.sum() > 0
        assert (model != world).sum() <= 1e-3 * model.sum() + 2, rot  # boundary rounding only
        # the scalar test the POUCT models use agrees on the cells the node sees
        vis = np.frombuffer(agent.problem.visibility[m.node_id], dtype=np.uint8).astype(bool)
        flat = (keys[:, 0] * S + keys[:, 1]) * S + keys[:, 2]
        scalar = np.array([agent.problem.in_view(m.node_id, view, 0, int(c)) for c in flat])
        assert scalar.any()
        assert (scalar != (world & vis)).sum() <= 1e-3 * model.sum() + 2, rot
        # the grid view of the pose the robot reports back is the model's view
        _, Rg = region.pose_world_to_grid(m.camera_pose7)
        np.testing.assert_allclose(Rg, view.matrix(), atol=1e-9)


@pytest.mark.parametrize("rot", sorted(ROTATIONS))
def test_move_poses_keep_the_camera_level_in_the_world(rot):
    """Camera +y (left) horizontal in the WORLD frame: no roll (agent module doc, ``look_pose``)."""
    _, moves = _planned(rot)
    for m, _ in moves:
        R = Rotation.from_quat(m.camera_pose7[3:]).as_matrix()
        assert abs(R[2, 1]) < 1e-6, (rot, m.node_id, R[:, 1])


def _world_level_frame(d_world) -> np.ndarray:
    """Columns (forward, left, up) of a world-level camera looking along ``d_world``, from yaw and
    pitch through scipy (extrinsic: pitch about y, then yaw about z)."""
    d = np.asarray(d_world, float) / np.linalg.norm(d_world)
    yaw, pitch = math.atan2(d[1], d[0]), -math.asin(d[2])
    return Rotation.from_euler("ZY", [yaw, pitch]).as_matrix()


@pytest.mark.parametrize("quat", [_quat_about((1, 0, 0), 17.0), _quat_about((1, 2, -0.5), 40.0),
                                  _quat_about((0, 1, 0), -65.0), [0.0, 0.0, 0.0, 1.0]])
def test_view_toward_with_the_world_up_is_level_in_the_world(quat):
    """``View.toward(d_grid, R.T z)`` turned into the world (R @ matrix) is the world-level camera
    looking along R @ d_grid, for grid directions all round (not straight up or down)."""
    R = Rotation.from_quat(quat).as_matrix()
    up = R.T @ np.array([0.0, 0.0, 1.0])
    rng = np.random.default_rng(5)
    for d in rng.normal(size=(40, 3)):
        if abs((R @ d)[2]) > 0.95 * np.linalg.norm(d):
            continue
        world = R @ View.toward(*d.tolist(), up.tolist()).matrix()
        np.testing.assert_allclose(world, _world_level_frame(R @ d), atol=1e-9)


def test_view_toward_straight_along_up_is_a_rotation_looking_there():
    for up in ([0.0, 0.0, 1.0], (Rotation.from_quat(_quat_about((1, 1, 0), 30.0)).as_matrix().T @ [0, 0, 1])):
        for sign in (1.0, -1.0):
            d = sign * np.asarray(up, float)
            M = View.toward(*d.tolist(), list(up)).matrix()
            np.testing.assert_allclose(M.T @ M, np.eye(3), atol=1e-9)
            assert np.linalg.det(M) == pytest.approx(1.0)
            np.testing.assert_allclose(M[:, 0], d / np.linalg.norm(d), atol=1e-12)


def test_greedy_look_frusta_are_the_views_frusta_in_a_pitched_region():
    """The agent's greedy look selection scores each direction with the frustum of the View it
    then installs (``frustum_mask`` of ``View.toward(d, up)``), also with a tilted up."""
    from genmos.planner.pomdp import CameraModel

    up = Rotation.from_quat(_quat_about((1, 0, 0), 17.0)).as_matrix().T @ np.array([0.0, 0.0, 1.0])
    cam = CameraModel(60.0, 1.33, 0.5, 6.0, 0.9)
    rng = np.random.default_rng(2)
    rel = rng.uniform(-6, 6, size=(3000, 3))
    dirs = rng.normal(size=(12, 3))
    w = np.ones(rel.shape[0])
    picked = SearchAgent._greedy_directions(rel, w, dirs, cam, 12, tuple(up))
    assert picked
    for f, inside in picked:
        expect = frustum_mask(rel, View.toward(*f.tolist(), tuple(up)), cam)
        np.testing.assert_array_equal(inside, expect)
