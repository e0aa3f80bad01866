"""The planning model's frustum, observation model, node visibility and baselines against
independent references written in the test (issue 14: each catches a deliberate bug)."""

from __future__ import annotations

import itertools
import math
import random

import numpy as np
import pytest
from planner_helpers import make_agent, true_detections, two_tables_config

from genmos.config import PlannerConfig, RewardConfig
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.region import SearchRegion
from genmos.planner.agent import PlannedFind, PlannedMove, look_pose
from genmos.planner.pomdp import (
    CameraModel,
    MosObservationModel,
    MosState,
    SearchProblem,
    View,
    frustum_mask,
)
from genmos.planner.view_graph import node_visibility

# --- reference frustum: half-spaces through the frustum's corners -----------------------------


def _frame(d):
    """(forward, left, up) of a level camera looking along d (left horizontal, up = f x left)."""
    f = np.asarray(d, float) / np.linalg.norm(d)
    h = np.hypot(f[0], f[1])
    left = np.array([0.0, 1.0, 0.0]) if h < 1e-12 else np.array([-f[1], f[0], 0.0]) / h
    return f, left, np.cross(f, left)


def _reference_frustum(rel, d, fov_deg, aspect, near, far):
    """(inside (N,), margin (N,)) of offsets ``rel`` for a camera looking along ``d``: the convex
    hull of the 8 corners of an image of width/height ``aspect``, as six half-spaces (near, far and
    four side planes through the apex and consecutive far-plane corners). ``margin``: distance to
    the nearest face (to skip cells on a face, where rounding decides)."""
    f, left, up = _frame(d)
    w = math.tan(math.radians(fov_deg) / 2.0)  # half image width at depth 1
    hh = w / aspect  # half image height at depth 1
    corners = [f + sy * w * left + sz * hh * up for sy, sz in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    x = rel @ f
    dists = [x - near, far - x]
    for a, b in zip(corners, corners[1:] + corners[:1]):
        n = np.cross(a, b)
        n = n if n @ f > 0 else -n
        dists.append(rel @ (n / np.linalg.norm(n)))
    dists = np.stack(dists, axis=1)
    return (dists >= 0).all(axis=1), np.abs(dists).min(axis=1)


S16 = 16


def _cells(size):
    g = np.stack(np.meshgrid(*[np.arange(size)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    return g, (g[:, 0] * size + g[:, 1]) * size + g[:, 2]


DIRECTIONS = [(1, 0, 0), (0.3, -1, 0.5), (-1, 0.2, -0.7), (0.1, 0.1, 1.0), (0.7, 0.7, 0.0), (0.0, -1, -0.25)]


@pytest.mark.parametrize("aspect", [1.33, 1.2, 0.75])
def test_in_view_matches_a_corner_built_frustum(aspect):
    """``SearchProblem.in_view`` and ``frustum_mask`` against the hull of the frustum's corners,
    with a non-square image: the vertical half-angle is atan(tan(h/2) / aspect)."""
    fov, near, far = 60.0, 0.5, 12.0
    node = (8.3, 7.6, 8.1)
    cam = CameraModel(fov, aspect, near, far, 0.9)
    p = SearchProblem(S16, [node], [[]], [bytearray([1]) * S16**3], [cam], RewardConfig(), 0.1, random.Random(0))
    keys, flat = _cells(S16)
    rel = keys + 0.5 - np.asarray(node)
    w = math.tan(math.radians(fov) / 2.0)
    for d in DIRECTIONS:
        view = View.toward(*map(float, d))
        ref, margin = _reference_frustum(rel, d, fov, aspect, near, far)
        sure = margin > 1e-9
        got = np.array([p.in_view(0, view, 0, int(c)) for c in flat])
        np.testing.assert_array_equal(got[sure], ref[sure])
        np.testing.assert_array_equal(frustum_mask(rel, view, cam)[sure], ref[sure])
        # the test discriminates: cells between the vertical and the horizontal half-angle exist
        f, left, up = _frame(d)
        x, z = rel @ f, np.abs(rel @ up)
        band = (x > near) & (x < far) & (np.abs(rel @ left) < 0.5 * x * w) & (z > x * min(w, w / aspect)) & (
            z < x * max(w, w / aspect))
        assert band.any()
        assert (ref[band] == (aspect < 1)).all()


def test_in_view_needs_the_node_visibility():
    cam = CameraModel(60.0, 1.33, 0.5, 12.0, 0.9)
    vis = bytearray([1]) * S16**3
    cell = (12 * S16 + 8) * S16 + 8  # straight ahead of the node
    vis[cell] = 0
    p = SearchProblem(S16, [(8.5, 8.5, 8.5)], [[]], [vis], [cam], RewardConfig(), 0.1, random.Random(0))
    view = View.toward(1.0, 0.0, 0.0)
    assert not p.in_view(0, view, 0, cell)
    assert p.in_view(0, view, 0, cell + S16 * S16)  # the next cell along the axis is visible


# --- observation model: several objects, brute force over the detection bitmask --------------

S8 = 8


def _flat8(i, j, k):
    return (i * S8 + j) * S8 + k


def _three_object_problem():
    cams = [CameraModel(60.0, 1.33, 0.5, 10.0, pd) for pd in (0.9, 0.6, 0.3)]
    vis = [bytearray([1]) * S8**3]
    return SearchProblem(S8, [(1.5, 4.0, 4.0)], [[]], vis, cams, RewardConfig(), 0.1, random.Random(7))


IN_VIEW = [_flat8(4, 4, 4), _flat8(5, 3, 4), _flat8(6, 4, 5)]  # ahead of the node along +x
OUT_OF_VIEW = [_flat8(0, 4, 4), _flat8(1, 0, 0), _flat8(4, 4, 7)]  # behind, beside, too high


def _reference_probability(detected, found, in_view, p_detect):
    """Product over objects: found -> never detected; in view -> Bernoulli(p_detect); else never."""
    prob = 1.0
    for j, (f, v, pd) in enumerate(zip(found, in_view, p_detect)):
        bit = detected >> j & 1
        if f or not v:
            prob *= 0.0 if bit else 1.0
        else:
            prob *= pd if bit else 1.0 - pd
    return prob


@pytest.mark.parametrize("found", [0b000, 0b001, 0b010, 0b101, 0b110])
@pytest.mark.parametrize("placement", list(itertools.product((0, 1), repeat=3)))
def test_observation_probability_is_the_product_and_sums_to_one(found, placement):
    p = _three_object_problem()
    O = MosObservationModel(p)
    view = View.toward(1.0, 0.0, 0.0)
    objs = tuple(IN_VIEW[j] if placement[j] else OUT_OF_VIEW[j] for j in range(3))
    for j in range(3):  # the placements are what they claim (checked with the corner-built frustum)
        rel = np.array(p.cell_center(objs[j])) - np.array(p.node_pos[0])
        assert bool(_reference_frustum(rel[None], (1, 0, 0), 60.0, 1.33, 0.5, 10.0)[0][0]) == bool(placement[j])
    s = MosState(0, view, found, objs)
    pds = [c.p_detect for c in p.cameras]
    total = 0.0
    for detected in range(8):
        got = O.probability(p.observation(detected), s, None)
        want = _reference_probability(detected, [found >> j & 1 for j in range(3)], placement, pds)
        assert got == pytest.approx(want, abs=1e-12), (detected, found, placement)
        if detected & found:
            assert got == 0.0  # an already-found object is never detected again
        total += got
    assert total == pytest.approx(1.0, abs=1e-12)


def test_observation_sampling_matches_the_probability():
    """``sample`` draws each observation as often as ``probability`` says (20000 draws, all three
    objects in view and unfound)."""
    p = _three_object_problem()
    O = MosObservationModel(p)
    s = MosState(0, View.toward(1.0, 0.0, 0.0), 0, tuple(IN_VIEW))
    n = 20000
    counts = np.bincount([O.sample(s, None).detected for _ in range(n)], minlength=8)
    probs = np.array([O.probability(p.observation(d), s, None) for d in range(8)])
    sd = np.sqrt(probs * (1 - probs) / n)
    assert (np.abs(counts / n - probs) <= 5 * sd + 1e-9).all()


def test_terminal_state_gives_only_the_null_observation():
    p = _three_object_problem()
    O = MosObservationModel(p)
    s = MosState(0, View.toward(1.0, 0.0, 0.0), 0b111, tuple(IN_VIEW))
    assert [O.probability(p.observation(d), s, None) for d in range(8)] == [1.0] + [0.0] * 7


# --- node visibility: the union of the six documented look directions ------------------------


def _reference_node_visibility(region, position_world, far_m, near_m):
    """Cells of G* whose centre is within [near, far] of the position and inside one of six
    frusta (100 deg, aspect 1, near 0, far ``far_m``) along the region's +-x, +-y, +-z."""
    S = region.octree_size
    keys, flat = _cells(S)
    origin = region.world_to_grid_coords(np.asarray(position_world, float)[None])[0]
    rel = keys + 0.5 - origin
    far_c, near_c = far_m / region.res, near_m / region.res
    t = math.tan(math.radians(50.0))
    seen = np.zeros(len(flat), dtype=bool)
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for sign in (1.0, -1.0):
            x = sign * rel[:, axis]
            seen |= (x >= 0) & (x <= far_c) & (np.abs(rel[:, others[0]]) <= x * t) & (
                np.abs(rel[:, others[1]]) <= x * t)
    d2 = (rel**2).sum(axis=1)
    seen &= (d2 >= near_c**2) & (d2 <= far_c**2)
    seen &= region.region_mask().reshape(-1)
    return seen, rel


ROTATIONS = {
    "identity": (0.0, 0.0, 0.0, 1.0),
    "yaw30": (0.0, 0.0, math.sin(math.radians(15)), math.cos(math.radians(15))),
    "pitch17": (math.sin(math.radians(8.5)), 0.0, 0.0, math.cos(math.radians(8.5))),
}


@pytest.mark.parametrize("rot", sorted(ROTATIONS))
def test_node_visibility_is_the_union_of_the_six_looks(rot):
    region = SearchRegion((0.3, -0.2, 1.0), (1.6, 1.6, 1.6), S16, 0.1, ROTATIONS[rot])
    occ = OccupancyOctree(region)  # empty: nothing occludes
    # a position off the cell centres, inside the region
    pos = region.grid_coords_to_world(np.array([[7.37, 8.61, 8.23]]))[0]
    far, near = 0.55, 0.05
    got = np.frombuffer(node_visibility(region, occ, pos, far, occlusion=True, near_m=near), dtype=np.uint8)
    ref, rel = _reference_node_visibility(region, pos, far, near)
    np.testing.assert_array_equal(got.astype(bool), ref)
    # every direction: the cells straight below (and above) the node, within range, are visible
    below = (np.hypot(rel[:, 0], rel[:, 1]) < 0.7) & (rel[:, 2] < -1.0) & ((rel**2).sum(axis=1) <= (far / 0.1) ** 2)
    above = (np.hypot(rel[:, 0], rel[:, 1]) < 0.7) & (rel[:, 2] > 1.0) & ((rel**2).sum(axis=1) <= (far / 0.1) ** 2)
    assert below.sum() >= 3 and above.sum() >= 3
    assert got[below].all() and got[above].all()


# --- baselines: no repeat of a Find that confirmed nothing -----------------------------------

BOOK = (0.8, 0.7, 0.8)


@pytest.mark.parametrize("name", ["greedy", "random"])
def test_baseline_does_not_repeat_a_failed_find(name):
    start = np.array([0.8, -0.8, 1.2])
    cfg = two_tables_config("occupancy")
    cfg["objects"] = [{"id": "cup", "size": 0.1, "prior": {"type": "groundtruth", "position": list(BOOK)}}]
    agent = make_agent(cfg, pose=look_pose(start, BOOK))
    agent.set_planner(PlannerConfig(type=name))
    pose = agent.camera_pose7
    dets = true_detections(agent, {"cup": BOOK}, pose)
    assert dets, "scene: the cup's cell must be visible from the start"
    agent.update(pose, dets)
    first = agent.plan()
    assert isinstance(first, PlannedFind) and first.object_ids == ["cup"]
    # the robot does not confirm it (a wrong location, say) and still detects the cup
    agent.update(pose, dets, objects_found=[], action=first)
    assert agent.last_detected == 1
    second = agent.plan()
    assert isinstance(second, PlannedMove), f"{name} repeated a Find that confirmed nothing"
    # after a Move, with the cup detected again (the robot came back), Find is allowed again
    agent.update(pose, dets, action=second)
    assert agent.last_detected == 1
    assert isinstance(agent.plan(), PlannedFind)


# --- a graph whose nodes see no cell -----------------------------------------------------------


def test_plan_when_no_node_sees_any_cell():
    """An 8 cm region and a camera whose near plane (0.2 m) is beyond every cell: every node's
    visibility is empty; planning still answers (a Move, the agent module doc's fallback view).
    (Before issue 9's fix, ``SearchAgent._node_blocks`` raised UFuncTypeError here.)"""
    cfg = {"search_region": {"octree_size": 8, "res": 0.01, "region_size": [0.08] * 3, "center": [0.0, 0.0, 1.0],
                             "inflation": 0.0},
           "objects": [{"id": "cup", "prior": {"type": "uniform"}}],
           "view_graph": {"num_nodes": 3, "num_candidates": 30}, "seed": 0}
    agent = make_agent(cfg, boxes=[((-1.0, -1.0, 0.0), (1.0, 1.0, 0.02))], pose=np.array([0, 0, 1.0, 0, 0, 0, 1.0]))
    agent.set_planner(PlannerConfig(num_sims=20))
    agent.prepare_planning()
    assert all(not any(v) for v in agent.problem.visibility)
    assert isinstance(agent.plan(), PlannedMove)
