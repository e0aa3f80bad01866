"""Obstacle inflation against a Euclidean distance transform (scipy's, a different algorithm from
the ball dilation it checks), the occupancy pyramid and ``is_free`` against dense references, and
``make_belief``'s choice of prior against priors rebuilt cell by cell in the test."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial.transform import Rotation

from genmos.config import BoxesPrior, GroundtruthPrior, OccupancyPrior, UniformPrior
from genmos.errors import InvalidInputError, InvalidKeyError
from genmos.octree import OccupancyOctree, SearchRegion
from genmos.octree.priors import make_belief

S, RES = 16, 0.1


@pytest.fixture(scope="module")
def region():
    return SearchRegion(center=(0.0, 0.0, 0.8), region_size=(1.6, 1.6, 1.6), octree_size=S, res=RES)


def _occupancy(region, inflation=0.0, seed=0, n=12) -> OccupancyOctree:
    occ = OccupancyOctree(region, inflation=inflation)
    rng = np.random.default_rng(seed)
    keys = rng.integers(0, S, size=(n, 3))
    occ.insert_point_cloud(region.grid_to_world(keys))
    return occ


@pytest.mark.parametrize("radius_cells", [0.0, 0.5, 0.999, 1.0, 1.5, 1.999, 2.0, 2.7])
def test_inflation_is_every_cell_within_the_radius_of_a_solid_cell(region, radius_cells):
    occ = _occupancy(region, inflation=radius_cells * RES)
    solid = occ.solid
    assert solid.sum() > 5
    dist = ndimage.distance_transform_edt(~solid)  # cells to the nearest solid cell centre
    expect = dist <= radius_cells + 1e-9
    np.testing.assert_array_equal(occ.inflated(), expect)
    assert occ.inflated() is occ.inflated()  # cached until the occupancy changes


def test_inflation_of_an_empty_grid_is_empty(region):
    occ = OccupancyOctree(region, inflation=0.35)
    assert not occ.inflated().any()


def test_inflated_cache_follows_new_points(region):
    occ = _occupancy(region, inflation=1.0 * RES)
    before = occ.inflated().copy()
    occ.insert_point_cloud(region.grid_to_world(np.array([[0, 0, 0], [15, 15, 15]])))
    assert occ.inflated()[0, 0, 0] and occ.inflated()[1, 0, 0] and occ.inflated()[15, 15, 14]
    assert occ.inflated().sum() > before.sum()


def test_is_free_against_the_inflated_grid_and_the_region(region):
    occ = _occupancy(region, inflation=1.0 * RES, seed=4)
    keys = np.argwhere(np.ones((S, S, S), dtype=bool))
    free = occ.is_free(region.grid_to_world(keys))
    np.testing.assert_array_equal(free, ~occ.inflated().reshape(-1) & region.region_mask().reshape(-1))
    outside = region.grid_to_world(np.array([[0, 0, 0]])) - [1.0, 0.0, 0.0]
    assert occ.is_free(np.vstack([outside, [[np.nan, 0.0, 0.8]]])).tolist() == [False, False]


@pytest.mark.parametrize("level", [0, 1, 2, 3, 4])
def test_occupied_at_every_level_against_dense_blocks(region, level):
    occ = _occupancy(region, seed=2)
    s, r = S >> level, 1 << level
    blocks = occ.solid.reshape(s, r, s, r, s, r).any(axis=(1, 3, 5))
    keys = np.argwhere(np.ones((s, s, s), dtype=bool))
    np.testing.assert_array_equal(occ.occupied_at(keys, level=level), blocks.reshape(-1))
    np.testing.assert_array_equal(occ.occupied_grid(level), blocks)
    with pytest.raises(InvalidKeyError):
        occ.occupied_at(np.array([[s, 0, 0]]), level=level)


def _occupancy_reference(region, occ, level, weight):
    """Ground values cell by cell: weight if its level-``level`` block holds a solid cell, else 1; 0 off G*."""
    mask = region.region_mask()
    r = 1 << level
    out = np.zeros((S, S, S))
    for i, j, k in np.argwhere(mask):
        bi, bj, bk = (i // r) * r, (j // r) * r, (k // r) * r
        block = occ.solid[bi:bi + r, bj:bj + r, bk:bk + r]
        out[i, j, k] = weight if block.any() else 1.0
    return out / out.sum()


def test_make_belief_default_is_the_occupancy_prior_when_there_are_obstacles(region):
    occ = _occupancy(region, seed=5)
    b = make_belief(region, None, occ)
    np.testing.assert_allclose(b.prob_grid(0), _occupancy_reference(region, occ, 2, 100.0), rtol=1e-12)
    uniform = region.region_mask() / region.region_mask().sum()
    np.testing.assert_allclose(make_belief(region, None, occ, prior_from_occupancy=False).prob_grid(0), uniform)
    np.testing.assert_allclose(make_belief(region, None, OccupancyOctree(region)).prob_grid(0), uniform)
    np.testing.assert_allclose(make_belief(region, None, None).prob_grid(0), uniform)
    np.testing.assert_allclose(make_belief(region, UniformPrior(), occ).prob_grid(0), uniform)


def test_make_belief_explicit_priors(region):
    occ = _occupancy(region, seed=6)
    b = make_belief(region, OccupancyPrior(level=1, weight=5.0), occ)
    np.testing.assert_allclose(b.prob_grid(0), _occupancy_reference(region, occ, 1, 5.0), rtol=1e-12)
    with pytest.raises(InvalidInputError, match=r"^occupancy prior needs an occupancy grid \(send a point cloud first\)$"):
        make_belief(region, OccupancyPrior(), None)
    target = region.grid_to_world(np.array([[3, 4, 5]]))[0]
    g = make_belief(region, GroundtruthPrior(position=target.tolist()), occ).prob_grid(0)
    assert g[3, 4, 5] == 1.0 and g.sum() == 1.0
    box = make_belief(region, BoxesPrior(boxes=[{"center": target.tolist(), "size": [0.05, 0.05, 0.05],
                                                 "weight": 7.0}]), occ).prob_grid(0)
    mask = region.region_mask()
    assert box[3, 4, 5] == pytest.approx(7.0 / (mask.sum() + 6.0))
    with pytest.raises(InvalidInputError, match=r"^unknown prior type int$"):
        make_belief(region, 3, occ)


def _overlap_lp(vox_center, box_center, A, half) -> float:
    """Largest margin t with a point x inside the voxel shrunk by t and the box shrunk by t (linear
    programming, scipy): > 0 iff the two solids share volume, 0 when they only touch."""
    from scipy.optimize import linprog

    rows, rhs = [], []
    for e in range(3):  # |x_e - v_e| + t <= 0.5
        for sgn in (1.0, -1.0):
            r = np.zeros(4)
            r[e], r[3] = sgn, 1.0
            rows.append(r)
            rhs.append(0.5 + sgn * vox_center[e])
    for i in range(3):  # |a_i . (x - c)| + t <= half_i
        for sgn in (1.0, -1.0):
            r = np.zeros(4)
            r[:3], r[3] = sgn * A[:, i], 1.0
            rows.append(r)
            rhs.append(half[i] + sgn * A[:, i] @ box_center)
    res = linprog(c=[0, 0, 0, -1.0], A_ub=np.array(rows), b_ub=np.array(rhs), bounds=[(None, None)] * 3 + [(None, 1.0)])
    return -res.fun if res.status == 0 else -1.0


@pytest.mark.parametrize("seed", range(2))
def test_box_overlap_against_linear_programming(region, seed):
    """The separating-axis test of ``box_overlap`` against an LP per voxel (rotated region-free boxes
    of random size and orientation); voxels whose LP margin is within 1e-6 of 0 are skipped."""
    from genmos.octree.observation import Detection, box_overlap

    rng = np.random.default_rng(seed)
    q = Rotation.random(random_state=seed).as_quat()
    size = rng.uniform(0.05, 0.45, 3)
    center = region.grid_to_world(np.array([[8, 8, 8]]))[0] + rng.uniform(-0.05, 0.05, 3)
    det = Detection("cup", box_center=tuple(center), box_quat=tuple(q), box_size=tuple(size))
    keys = np.argwhere(np.ones((S, S, S), dtype=bool))
    near = keys[(np.abs(keys - 8) <= 4).all(axis=1)]
    near = near[rng.choice(len(near), 150, replace=False)]
    got = box_overlap(region, near, det)
    A = region.R.T @ Rotation.from_quat(q).as_matrix()
    c = region.world_to_grid_coords(center[None])[0]
    margins = np.array([_overlap_lp(k + 0.5, c, A, size / 2.0 / RES) for k in near])
    sure = np.abs(margins) > 1e-6
    assert sure.sum() > 0.9 * len(near) and got[sure].any() and (~got[sure]).any()
    np.testing.assert_array_equal(got[sure], margins[sure] > 0)
    assert box_overlap(region, np.zeros((0, 3), dtype=np.int64), det).shape == (0,)


def test_box_overlap_touching_faces_do_not_overlap(region):
    """An axis-aligned box covering exactly cells 4..5 in x (faces on cell boundaries) labels those
    cells and not their face neighbours 3 and 6."""
    from genmos.octree.observation import Detection, box_overlap

    lo = region.grid_coords_to_world(np.array([[4.0, 4.0, 4.0]]))[0]
    hi = region.grid_coords_to_world(np.array([[6.0, 5.0, 5.0]]))[0]
    det = Detection("cup", box_center=tuple((lo + hi) / 2), box_size=tuple(np.abs(hi - lo)))
    keys = np.array([[3, 4, 4], [4, 4, 4], [5, 4, 4], [6, 4, 4], [4, 3, 4], [4, 5, 4], [4, 4, 5]])
    assert box_overlap(region, keys, det).tolist() == [False, True, True, False, False, False, False]


def test_groundtruth_prior_refusals_name_the_position(region):
    from genmos.octree.priors import groundtruth_prior

    with pytest.raises(InvalidInputError, match=r"^groundtruth position must be 3 finite numbers, got \[0, 0\]$"):
        groundtruth_prior(region, [0, 0])
    with pytest.raises(InvalidInputError,
                       match=r"^groundtruth position \[5\.0, 0\.0, 0\.8\] is outside the search region$"):
        groundtruth_prior(region, [5.0, 0.0, 0.8])


@pytest.mark.parametrize("seed", range(3))
def test_unique_is_numpys_sorted_unique(seed):
    from genmos.octree.belief import _unique

    x = np.random.default_rng(seed).integers(0, 6, size=40)
    np.testing.assert_array_equal(_unique(x), np.unique(x))
    np.testing.assert_array_equal(_unique(np.array([3, 3, 3])), [3])
    assert _unique(np.zeros(0, dtype=np.int64)).shape == (0,)
