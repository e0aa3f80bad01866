"""Argument checks and query edge cases of the octree belief and the detections, against dense
brute-force references written here: ``OctreeBelief.__init__`` refusals, ``top_k`` / ``above``
at every k and threshold boundary, the input checks of ``genmos.octree._checks``, and
``Detection.validate``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from genmos.errors import InvalidInputError, InvalidKeyError, InvalidPoseError
from genmos.octree import OctreeBelief
from genmos.octree._checks import (
    check_keys,
    check_points,
    check_pose7,
    check_vec3,
    is_power_of_two,
    quat_to_matrix,
)
from genmos.octree.observation import Detection


@pytest.mark.parametrize("size", [0, 1, 3, 6, 257, 512, 2.0, True, "4"])
def test_belief_size_must_be_a_power_of_two_in_2_to_256(size):
    with pytest.raises(InvalidInputError, match=r"^belief size must be a power of two in 2\.\.256, got "):
        OctreeBelief(size)


def test_belief_smallest_size_and_levels():
    b = OctreeBelief(2)
    assert (b.size, b.max_level, len(b.levels)) == (2, 1, 2)
    assert b.prob_grid(0).tolist() == np.full((2, 2, 2), 1 / 8).tolist() and b.prob_grid(1).tolist() == [[[1.0]]]
    assert [b.level_size(lv) for lv in (0, 1)] == [2, 1]


@pytest.mark.parametrize("mask, match", [
    (np.ones((4, 4, 4), dtype=np.int64), r"^region_mask must be a bool \(4, 4, 4\) array, got int64 \(4, 4, 4\)"),
    (np.ones((4, 4, 2), dtype=bool), r"^region_mask must be a bool \(4, 4, 4\) array, got bool \(4, 4, 2\)"),
    (np.zeros((4, 4, 4), dtype=bool), r"^belief has zero total mass"),
])
def test_belief_region_mask_refusals(mask, match):
    with pytest.raises(InvalidInputError, match=match):
        OctreeBelief(4, mask)


@pytest.mark.parametrize("values, match", [
    (np.ones((4, 4, 2)), r"^values must have shape \(4, 4, 4\), got \(4, 4, 2\)"),
    (np.full((4, 4, 4), np.nan), r"^values must be finite and >= 0"),
    (np.where(np.eye(4, dtype=bool)[:, :, None], np.inf, 1.0) * np.ones((4, 4, 4)), r"^values must be finite"),
    (np.full((4, 4, 4), -1e-300), r"^values must be finite and >= 0"),
    (np.zeros((4, 4, 4)), r"^belief has zero total mass"),
])
def test_belief_values_refusals(values, match):
    with pytest.raises(InvalidInputError, match=match):
        OctreeBelief(4, values=values)


def test_belief_values_masked_outside_the_region_and_not_aliased():
    rng = np.random.default_rng(0)
    vals = rng.random((4, 4, 4))
    mask = rng.random((4, 4, 4)) < 0.5
    b = OctreeBelief(4, region_mask=mask, values=vals)
    ref = np.where(mask, vals, 0.0)
    np.testing.assert_allclose(b.prob_grid(0), ref / ref.sum(), rtol=1e-12)
    np.testing.assert_allclose(b.prob_grid(1), ref.reshape(2, 2, 2, 2, 2, 2).sum(axis=(1, 3, 5)) / ref.sum(),
                               rtol=1e-12)
    vals[:] = 0.0  # the belief keeps its own copy
    assert b.normalizer > 0 and b.prob_grid(0).sum() == pytest.approx(1.0)
    with pytest.raises(InvalidInputError, match="zero total mass"):
        OctreeBelief(4, region_mask=np.zeros((4, 4, 4), dtype=bool), values=np.ones((4, 4, 4)))


def _dense_ranking(grid: np.ndarray) -> list[tuple[int, float]]:
    """(linear index, value) of the nonzero cells, by value descending then index ascending."""
    flat = grid.ravel()
    return sorted(((i, float(v)) for i, v in enumerate(flat) if v > 0), key=lambda t: (-t[1], t[0]))


@pytest.fixture(scope="module")
def tied_belief():
    """8^3 with a few distinct values, many ties and zeros."""
    rng = np.random.default_rng(3)
    vals = rng.choice([0.0, 0.0, 1.0, 2.0, 5.0], size=(8, 8, 8))
    return OctreeBelief(8, values=vals), vals


@pytest.mark.parametrize("level", [0, 1, 2])
def test_top_k_every_k_against_a_dense_ranking(tied_belief, level):
    b, vals = tied_belief
    s = 8 >> level
    g = vals.reshape(s, 1 << level, s, 1 << level, s, 1 << level).sum(axis=(1, 3, 5))
    ranking = _dense_ranking(g)
    total = vals.sum()
    n = len(ranking)
    for k in sorted({0, 1, 2, 3, n // 2, n - 1, n, n + 1, 10 * n}):
        keys, probs = b.top_k(k, level=level)
        expect = ranking[:k]
        assert keys.dtype == np.int64 and keys.shape == (len(expect), 3)
        assert [int(np.ravel_multi_index(tuple(kk), (s, s, s))) for kk in keys] == [i for i, _ in expect], (k, level)
        np.testing.assert_allclose(probs, [v / total for _, v in expect], rtol=1e-12)


@pytest.mark.parametrize("k", [-1, 1.0, "2", None])
def test_top_k_refuses_k_that_is_not_a_nonnegative_integer(k):
    with pytest.raises(InvalidInputError, match=r"^k must be an integer >= 0, got "):
        OctreeBelief(4).top_k(k)


def test_top_k_accepts_numpy_integers():
    assert OctreeBelief(4).top_k(np.int64(3))[0].shape == (3, 3)


def test_above_threshold_is_inclusive_and_never_returns_zero_cells(tied_belief):
    b, vals = tied_belief
    total = vals.sum()
    ranking = _dense_ranking(vals)
    for thr in (-1.0, 0.0, 1.0 / total, 2.0 / total, 5.0 / total, 5.0 / total + 1e-9, 1.0):
        keys, probs = b.above(thr)
        expect = [(i, v) for i, v in ranking if v / total >= thr]
        assert [int(np.ravel_multi_index(tuple(k), (8, 8, 8))) for k in keys] == [i for i, _ in expect], thr
        np.testing.assert_allclose(probs, [v / total for _, v in expect], rtol=1e-12)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(InvalidInputError, match=r"^threshold must be finite"):
            b.above(bad)


@pytest.mark.parametrize("n, ok", [(1, True), (2, True), (64, True), (np.int32(8), True), (0, False), (-4, False),
                                   (6, False), (True, False), (4.0, False)])
def test_is_power_of_two(n, ok):
    assert bool(is_power_of_two(n)) is ok


def test_quat_to_matrix_against_scipy_and_refusals():
    rng = np.random.default_rng(1)
    for q in Rotation.random(20, random_state=1).as_quat():
        np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
        q2 = q * (1.0 + 0.9e-6 * rng.choice([-1, 1]))  # within the tolerance: renormalized
        np.testing.assert_allclose(quat_to_matrix(q2), Rotation.from_quat(q).as_matrix(), atol=1e-9)
    with pytest.raises(InvalidPoseError, match=r"^box must have 4 entries \(x, y, z, w\), got shape \(3,\)"):
        quat_to_matrix([0, 0, 1], "box")
    with pytest.raises(InvalidPoseError, match=r"^box has NaN/inf entries"):
        quat_to_matrix([0, 0, math.nan, 1], "box")
    with pytest.raises(InvalidPoseError, match=r"^box is not unit length \(norm 2\)"):
        quat_to_matrix([0, 0, 0, 2], "box")


def test_check_pose7_position_and_rotation():
    q = Rotation.from_euler("z", 30, degrees=True).as_quat()
    p, R = check_pose7([1.0, -2.0, 3.0, *q])
    assert p.tolist() == [1.0, -2.0, 3.0]
    np.testing.assert_allclose(R, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    for bad in ([0.0] * 6, [math.nan, 0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0, 3]):
        with pytest.raises(InvalidPoseError):
            check_pose7(bad)


def test_check_vec3_keys_and_points():
    assert check_vec3([1, 2, 3], "v").tolist() == [1.0, 2.0, 3.0]
    assert check_vec3([1e-9, 2, 3], "v", positive=True).dtype == np.float64
    with pytest.raises(InvalidInputError, match=r"^v must be 3 finite numbers, got \[1, 2\]"):
        check_vec3([1, 2], "v")
    with pytest.raises(InvalidInputError, match=r"^v must be 3 finite numbers"):
        check_vec3([1, 2, math.inf], "v")
    with pytest.raises(InvalidInputError, match=r"^v entries must be > 0, got \[1\.0, 0\.0, 3\.0\]"):
        check_vec3([1, 0, 3], "v", positive=True)
    assert check_vec3([1, 0, -3], "v").tolist() == [1.0, 0.0, -3.0]  # sign free unless positive
    assert check_keys([1, 2, 3], 4).tolist() == [[1, 2, 3]]
    assert check_keys(np.zeros((0, 3), dtype=float), 4).shape == (0, 3)  # empty: any dtype
    assert check_keys(np.array([[0, 0, 3]], dtype=np.int32), 4).dtype == np.int64
    with pytest.raises(InvalidKeyError, match=r"^keys out of range \[0, 4\) at this level, e.g. \[0, 4, 0\]"):
        check_keys([[1, 1, 1], [0, 4, 0]], 4)
    with pytest.raises(InvalidKeyError, match=r"e\.g\. \[-1, 0, 0\]"):
        check_keys([[-1, 0, 0]], 4)
    with pytest.raises(InvalidInputError, match=r"^keys must have an integer dtype, got float64"):
        check_keys([[0.0, 1.0, 2.0]], 4)
    with pytest.raises(InvalidInputError, match=r"^k must be an \(N, 3\) integer array, got shape \(2, 2\)"):
        check_keys([[0, 1], [1, 2]], 4, "k")
    assert check_points([1, 2, 3]).tolist() == [[1.0, 2.0, 3.0]]
    assert check_points(np.ones((2, 3), dtype=bool)).dtype == np.float64
    with pytest.raises(InvalidInputError, match=r"^pts must be a numeric \(N, 3\) array, got shape \(2, 2\)"):
        check_points(np.ones((2, 2)), "pts")
    with pytest.raises(InvalidInputError, match=r"must be a numeric"):
        check_points(np.array([["a", "b", "c"]]))


@pytest.mark.parametrize("det, exc, match", [
    (Detection(""), InvalidInputError, r"^detection label must be a non-empty string, got ''"),
    (Detection(3), InvalidInputError, r"^detection label must be a non-empty string, got 3"),
    (Detection("cup", score=1.5), InvalidInputError, r"^detection score must be in \[0, 1\], got 1\.5"),
    (Detection("cup", score=-0.1), InvalidInputError, r"^detection score must be in"),
    (Detection("cup", score=math.nan), InvalidInputError, r"^detection score must be in"),
    (Detection("cup", box_size=(1, 1, 1)), InvalidInputError, r"^detection of 'cup' has a box size/orientation but no"),
    (Detection("cup", box_quat=(0, 0, 0, 1)), InvalidInputError, r"has a box size/orientation but no center"),
    (Detection("cup", box_center=(0, 0, 0)), InvalidInputError, r"^detection box of 'cup' needs a box_size"),
    (Detection("cup", box_center=(0, 0), box_size=(1, 1, 1)), InvalidInputError, r"^box center of 'cup' must be 3"),
    (Detection("cup", box_center=(0, 0, 0), box_size=(1, 0, 1)), InvalidInputError, r"^box size of 'cup' entries must"),
    (Detection("cup", box_center=(0, 0, 0), box_size=(1, 1, 1), box_quat=(0, 0, 0, 2)), InvalidPoseError,
     r"^box orientation of 'cup' is not unit"),
])
def test_detection_validate_refusals(det, exc, match):
    with pytest.raises(exc, match=match):
        det.validate()


@pytest.mark.parametrize("det", [Detection("cup"), Detection("cup", score=0.0), Detection("cup", score=1.0),
                                 Detection("cup", box_center=(0, 0, 0), box_size=(0.1, 0.2, 0.3)),
                                 Detection("cup", box_center=(0, 0, 0), box_size=(1, 1, 1), box_quat=(0, 0, 0, 1))])
def test_detection_validate_accepts(det):
    det.validate()
    assert det.has_box == (det.box_center is not None)


def test_values_is_a_read_only_view_of_the_ground_level_by_default():
    b = OctreeBelief(4, values=np.arange(64, dtype=float).reshape(4, 4, 4) + 1.0)
    v = b.values()
    assert v.shape == (4, 4, 4) and v[3, 3, 3] == b.values(0)[3, 3, 3]
    assert b.values(1).shape == (2, 2, 2) and b.values(2).shape == (1, 1, 1)
    with pytest.raises(ValueError):
        v[0, 0, 0] = 5.0
    assert b.prob_grid(0)[0, 0, 0] == pytest.approx(1.0 / b.values(2)[0, 0, 0])
