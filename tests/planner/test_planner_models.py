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


def problem(facing=None, vis=None, p_detect=0.9, reward=None):
    # node 0 at (1.5, 4, 4), node 1 at (6.5, 4, 4); both see every cell unless ``vis`` says otherwise
    nodes = [(1.5, 4.0, 4.0), (6.5, 4.0, 4.0)]
    visibility = vis or [bytearray([1]) * S**3, bytearray([1]) * S**3]
    cams = [CameraModel(60.0, 1.0, 0.5, 10.0, p_detect), CameraModel(60.0, 1.0, 0.5, 10.0, p_detect)]
    return SearchProblem(S, nodes, [[1], [0]], visibility, cams, reward or RewardConfig(), 0.1,
                         random.Random(0), find_facing_tol_deg=facing)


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


def test_move_looks_at_an_unfound_target_and_costs():
    p = problem()
    T, R = MosTransitionModel(p), MosRewardModel(p)
    s = MosState(0, PLUS_X, 0b01, (flat(4, 4, 4), flat(6, 4, 0)))  # object 0 found: look at object 1
    s2 = T.sample(s, Move(1))
    assert s2.node == 1 and s2.found == 0b01
    c = (6.5, 4.5, 0.5)
    d = np.subtract(c, p.node_pos[1])
    np.testing.assert_allclose([s2.view.fx, s2.view.fy, s2.view.fz], d / np.linalg.norm(d))
    assert p.in_view(1, s2.view, 1, s.objs[1])
    r = p.reward
    expect = r.step_cost + r.cost_per_m * 0.5 + r.cost_per_rad * PLUS_X.angle_to(s2.view)
    assert R.sample(s, Move(1), s2) == pytest.approx(-expect)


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


def test_heuristic_rollout_prefers_find_then_seeing_nodes():
    p = problem()
    pol = MosPolicyModel(p, "heuristic")
    s = MosState(0, PLUS_X, 0, (flat(4, 4, 4), flat(0, 0, 0)))
    assert pol.rollout(s) is FIND
    # nothing in view from node 0's view; only node 1 sees object 0's cell
    vis0 = bytearray(S**3)
    vis1 = bytearray(S**3)
    vis1[flat(0, 4, 4)] = 1
    p = problem(vis=[vis0, vis1])
    pol = MosPolicyModel(p, "heuristic")
    s = MosState(0, PLUS_X, 0, (flat(0, 4, 4), flat(0, 0, 0)))
    assert {pol.rollout(s).name for _ in range(20)} == {"move-1"}
    acts = pol.get_all_actions(state=s)
    assert isinstance(acts, list) and [a.name for a in acts] == ["find", "move-0", "move-1"]
    rnd = MosPolicyModel(p, "random")
    assert {rnd.rollout(s).name for _ in range(200)} == {"find", "move-0", "move-1"}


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
