"""3D-MOS POMDP models on a synthetic SearchProblem (no octree needed)."""

from __future__ import annotations

import random

import numpy as np
import pytest

from genmos.config import RewardConfig
from genmos.planner.pomdp import (
    FIND,
    BeliefSampler,
    CameraModel,
    MosObservationModel,
    MosPolicyModel,
    MosRewardModel,
    MosState,
    MosTransitionModel,
    Move,
    SearchProblem,
    View,
    detection_probability,
)

S = 8


def flat(i, j, k):
    return (i * S + j) * S + k


def problem(facing=None, vis=None, p_detect=0.9, reward=None, motion=None):
    # node 0 at (1.5, 4, 4), node 1 at (6.5, 4, 4); both see every cell unless ``vis`` says otherwise
    nodes = [(1.5, 4.0, 4.0), (6.5, 4.0, 4.0)]
    visibility = vis or [bytearray([1]) * S**3, bytearray([1]) * S**3]
    cams = [CameraModel(60.0, 1.0, 0.5, 10.0, p_detect), CameraModel(60.0, 1.0, 0.5, 10.0, p_detect)]
    return SearchProblem(S, nodes, [[1], [0]], visibility, cams, reward or RewardConfig(), 0.1,
                         random.Random(0), find_facing_tol_deg=facing, motion=motion)


PLUS_X = View.toward(1.0, 0.0, 0.0)


def test_view_toward_is_orthonormal_and_level():
    for d in [(1, 0, 0), (0.3, -2, 0.5), (0, 0, 1), (0, 0, -3), (-1, 1, 1)]:
        v = View.toward(*map(float, d))
        R = v.matrix()
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 0], np.asarray(d) / np.linalg.norm(d))
        assert abs(R[2, 1]) < 1e-12  # left axis horizontal: no roll


def test_find_declares_objects_in_view_and_rewards():
    p = problem()
    T, R = MosTransitionModel(p), MosRewardModel(p)
    r = p.reward
    both = MosState(0, PLUS_X, 0, (flat(4, 4, 4), flat(5, 4, 4)))
    s2 = T.sample(both, FIND)
    assert s2.found == 0b11
    assert R.sample(both, FIND, s2) == pytest.approx(2 * r.r_find_correct - r.step_cost)
    one = MosState(0, PLUS_X, 0, (flat(4, 4, 4), flat(0, 0, 0)))  # object 1 behind the camera
    s2 = T.sample(one, FIND)
    assert s2.found == 0b01
    assert R.sample(one, FIND, s2) == pytest.approx(r.r_find_correct - r.step_cost)
    none = MosState(0, PLUS_X, 0, (flat(0, 4, 4), flat(1, 0, 7)))
    s2 = T.sample(none, FIND)
    assert s2.found == 0
    assert R.sample(none, FIND, s2) == pytest.approx(r.r_find_wrong - r.step_cost)


def test_find_needs_visibility_and_facing_tolerance():
    occluded = [bytearray(S**3), bytearray(S**3)]
    p = problem(vis=occluded)
    s = MosState(0, PLUS_X, 0, (flat(4, 4, 4), flat(0, 0, 0)))
    assert MosTransitionModel(p).sample(s, FIND).found == 0
    cell = flat(5, 5, 4)  # centre (5.5, 5.5, 4.5): 21.6 deg off the view axis, inside the frustum
    s = MosState(0, PLUS_X, 0, (cell, flat(0, 0, 0)))
    assert MosTransitionModel(problem()).sample(s, FIND).found == 0b01
    assert MosTransitionModel(problem(facing=10.0)).sample(s, FIND).found == 0
    assert MosTransitionModel(problem(facing=25.0)).sample(s, FIND).found == 0b01


def test_move_takes_the_installed_view_whatever_the_targets_and_costs_seconds():
    # (deliberately changed: the model used to turn toward the sampled target cell)
    from genmos.config import MotionConfig

    motion = MotionConfig(linear_speed=0.5, angular_speed=0.25)
    p = problem(motion=motion)
    down = View.toward(0.0, 0.3, -1.0)
    p.set_views([[PLUS_X], [down, PLUS_X]], [[[0.1, 0.0]], [[0.2, 0.0], [0.0, 0.3]]])
    T, R = MosTransitionModel(p), MosRewardModel(p)
    for objs in [(flat(4, 4, 4), flat(6, 4, 0)), (flat(0, 0, 0), flat(7, 7, 7)), (-1, flat(1, 1, 1))]:
        s = MosState(0, PLUS_X, 0, objs)
        s2 = T.sample(s, Move(1))
        assert s2.node == 1 and s2.look == 0 and s2.view is down and s2.objs == objs
        s3 = T.sample(s, Move(1, 1))
        assert s3.look == 1 and s3.view is PLUS_X
    r = p.reward
    # 0.5 m at 0.5 m/s and the rotation from +x to ``down`` at 0.25 rad/s, in seconds x cost_per_s
    rot = PLUS_X.rotation_to(down)
    R_a, R_b = PLUS_X.matrix(), down.matrix()
    assert rot == pytest.approx(np.arccos((np.trace(R_a.T @ R_b) - 1) / 2))
    s2 = T.sample(MosState(0, PLUS_X, 0, (0, 0)), Move(1))
    expect = r.step_cost + r.cost_per_s * (0.5 / 0.5 + rot / 0.25)
    assert R.sample(MosState(0, PLUS_X, 0, (0, 0)), Move(1), s2) == pytest.approx(-expect)
    assert p.move_cost(0, PLUS_X, 1, down) == pytest.approx(expect)
    # a look in place costs only the turn
    s4 = T.sample(s2, Move(1, 1))
    assert R.sample(s2, Move(1, 1), s4) == pytest.approx(-(r.step_cost + r.cost_per_s * rot / 0.25))


def test_rotation_angle_is_the_geodesic_between_orientations():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = (View.toward(*rng.normal(size=3)) for _ in range(2))
        ref = (Rotation.from_matrix(a.matrix()).inv() * Rotation.from_matrix(b.matrix())).magnitude()
        assert a.rotation_to(b) == pytest.approx(ref, abs=1e-7)
        assert a.rotation_to(b) >= a.angle_to(b) - 1e-9


def test_terminal_states_are_absorbing_with_zero_reward():
    p = problem()
    T, O, R = MosTransitionModel(p), MosObservationModel(p), MosRewardModel(p)
    s = MosState(0, PLUS_X, 0b11, (-1, -1))
    for a in (FIND, Move(1), Move(0)):
        assert T.sample(s, a) is s
        assert R.sample(s, a, s) == 0.0
        assert O.sample(s, a).detected == 0


def test_observation_model_distribution():
    p = problem(p_detect=0.7)
    O = MosObservationModel(p)
    s = MosState(0, PLUS_X, 0, (flat(4, 4, 4), flat(0, 0, 0)))  # object 0 in view, object 1 not
    n = 4000
    counts = {}
    for _ in range(n):
        o = O.sample(s, FIND).detected
        counts[o] = counts.get(o, 0) + 1
    assert set(counts) <= {0, 1}
    assert counts[1] / n == pytest.approx(0.7, abs=0.03)
    total = sum(O.probability(p.observation(m), s, FIND) for m in range(4))
    assert total == pytest.approx(1.0)
    assert O.probability(p.observation(0b10), s, FIND) == 0.0


def test_detection_probability_from_detector():
    assert detection_probability(1e5, 0.1, 0.8) == pytest.approx(0.8)
    assert detection_probability(3.0, 1.0) == pytest.approx(0.75)
    assert detection_probability(1e9, 0.0) == pytest.approx(0.999)


def test_heuristic_rollout_reads_the_history_not_the_hidden_cells():
    # (deliberately changed: the rollout used to Find when the state's target was in view)
    p = problem()
    p.set_views([[PLUS_X], [PLUS_X]], [[[0.0, 0.0]], [[0.5, 0.0]]])
    pol = MosPolicyModel(p, "heuristic")
    in_view = MosState(0, PLUS_X, 0, (flat(4, 4, 4), flat(0, 0, 0)))
    elsewhere = MosState(0, PLUS_X, 0, (flat(0, 0, 0), flat(0, 1, 0)))
    seen = ((Move(0), p.observation(0b01)),)
    missed = ((Move(0), p.observation(0)),)
    for s in (in_view, elsewhere):  # same history, same choice wherever the targets are
        assert pol.rollout(s, seen) is FIND
        assert pol.rollout(s, missed) is not FIND
    p.root_detected = 0b10  # the real last observation, at the root (no history yet)
    assert pol.rollout(elsewhere, ()) is FIND
    assert pol.rollout(MosState(0, PLUS_X, 0b10, elsewhere.objs), ()) is not FIND  # already found
    # Moves weighted by the belief mass their view sees: node 1's view sees 0.5, node 0's none
    p.root_detected = 0
    names = [pol.rollout(s, missed).name for s in (in_view, elsewhere) for _ in range(200)]
    assert names.count("move-1") > 0.95 * len(names)
    # Find is legal only right after a detection (the state's cells do not matter)
    for s in (in_view, elsewhere):
        assert [a.name for a in pol.get_all_actions(state=s)] == ["move-0", "move-1"]
        assert [a.name for a in pol.get_all_actions(state=s, history=seen)] == ["find", "move-0", "move-1"]
    # without a state (nodes pomdp-py expands in rollouts): the node of the history's last Move
    assert [a.name for a in pol.get_all_actions(history=((Move(1), p.observation(0)),))] == ["move-1", "move-0"]
    p.find_needs_detection = False
    assert [a.name for a in pol.get_all_actions(state=in_view)] == ["find", "move-0", "move-1"]
    rnd = MosPolicyModel(p, "random")
    assert {rnd.rollout(in_view).name for _ in range(200)} == {"find", "move-0", "move-1"}


def test_target_rollout_reads_the_sampled_cells():
    p = problem()
    right, left = View.toward(1.0, 0.0, 0.0), View.toward(-1.0, 0.0, 0.0)
    p.set_views([[right, left], [left]], [[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0]]])
    pol = MosPolicyModel(p, "target")
    missed = ((Move(1), p.observation(0)),)
    # the cell (0, 4, 4) is left of both nodes: node 0's left look and node 1's look see it
    s = MosState(0, PLUS_X, 0, (flat(0, 4, 4), -1), look=0)
    assert {pol.rollout(s, missed).name for _ in range(40)} == {"move-0-look1", "move-1"}


def test_move_targets_all_nodes_or_neighbours():
    nodes = [(1.5, 4.0, 4.0), (4.0, 4.0, 4.0), (6.5, 4.0, 4.0)]
    vis = [bytearray([1]) * S**3] * 3
    cams = [CameraModel(60.0, 1.0, 0.5, 10.0, 0.9)]
    args = (S, nodes, [[1], [0, 2], [1]], vis, cams, RewardConfig(), 0.1, random.Random(0))
    p_all = SearchProblem(*args, move_to="all")
    p_nb = SearchProblem(*args, move_to="neighbors")
    two = [View.toward(1.0, 0.0, 0.0), View.toward(0.0, 1.0, 0.0)]
    for p in (p_all, p_nb):
        p.set_views([two, two, two])
    assert [a.name for a in p_all.actions[0]] == ["find", "move-0", "move-0-look1", "move-1", "move-2"]
    assert [a.name for a in p_nb.actions[0]] == ["find", "move-0", "move-0-look1", "move-1"]
    with pytest.raises(ValueError):
        SearchProblem(*args, move_to="nowhere")


def test_actions_are_hashable_with_names():
    assert Move(3) == Move(3) and hash(Move(3)) == hash(Move(3)) and Move(3) != Move(4)
    assert str(Move(3)) == "move-3" and str(FIND) == "find" and FIND != Move(0)


class _FakeBelief:
    """Two cells with weights 3:1."""

    def sample(self, n, level=0, rng=None):
        keys = np.array([[1, 2, 3], [4, 5, 6]])
        return keys[(rng.random(n) >= 0.75).astype(int)]


def test_belief_sampler_draws_joint_states_in_batches():
    p = problem()
    bs = BeliefSampler(p, [_FakeBelief(), _FakeBelief()], 0, PLUS_X, 0b10, np.random.default_rng(0), batch=500)
    states = [bs.random() for _ in range(2000)]
    assert all(s.objs[1] == -1 and s.found == 0b10 and s.node == 0 for s in states)
    frac = np.mean([s.objs[0] == flat(1, 2, 3) for s in states])
    assert frac == pytest.approx(0.75, abs=0.04)
