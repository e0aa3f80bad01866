"""Priors: G* restriction, occupancy prior near surfaces, prior kept exactly by updates."""

import numpy as np
import pytest
from scipy import ndimage

from genmos.config import BoxesPrior, GroundtruthPrior, OccupancyPrior, PriorBox, UniformPrior
from genmos.errors import InvalidInputError
from genmos.octree import (
    OccupancyOctree,
    SearchRegion,
    boxes_prior,
    groundtruth_prior,
    make_belief,
    occupancy_prior,
    uniform_prior,
)


@pytest.fixture
def region():
    # 16^3 cube, region box smaller than the cube: 1.2 x 1.0 x 0.8 m
    return SearchRegion(
        center=(0.0, 0.0, 0.4), region_size=(1.2, 1.0, 0.8), octree_size=16, res=0.1
    )


def box_surface_cloud(lo, hi, step=0.02):
    """Points on the six faces of an axis-aligned box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        gu = np.arange(lo[u], hi[u] + 1e-9, step)
        gv = np.arange(lo[v], hi[v] + 1e-9, step)
        U, V = np.meshgrid(gu, gv)
        for side in (lo[axis], hi[axis]):
            p = np.zeros((U.size, 3))
            p[:, axis], p[:, u], p[:, v] = side, U.ravel(), V.ravel()
            out.append(p)
    return np.vstack(out)


@pytest.fixture
def occupancy(region):
    occ = OccupancyOctree(region)
    occ.insert_point_cloud(box_surface_cloud((-0.6, -0.5, 0.0), (-0.4, -0.3, 0.2)))
    return occ


def all_priors(region, occupancy):
    return {
        "uniform": uniform_prior(region),
        "occupancy": occupancy_prior(region, occupancy),
        "boxes": boxes_prior(
            region, [PriorBox(center=(0.3, 0.2, 0.2), size=(0.4, 0.4, 0.4), weight=50.0)]
        ),
        "groundtruth": groundtruth_prior(region, (0.25, -0.15, 0.35)),
    }


def test_mass_outside_region_is_exactly_zero(region, occupancy):
    mask = region.region_mask()
    assert 0 < mask.sum() < 16**3
    for name, b in all_priors(region, occupancy).items():
        assert (b.values(0)[~mask] == 0).all(), name
        assert b.prob_grid(0)[mask].sum() == pytest.approx(1.0), name
        keys = b.sample(2000, rng=np.random.default_rng(0))
        assert mask[keys[:, 0], keys[:, 1], keys[:, 2]].all(), name


def test_uniform_prior_values(region):
    b = uniform_prior(region)
    assert b.normalizer == region.region_mask().sum()
    assert np.array_equal(b.values(0), region.region_mask().astype(float))


def test_occupancy_prior_puts_mass_near_box_surfaces(region, occupancy):
    b = occupancy_prior(region, occupancy, level=2, weight=100.0)
    p = b.prob_grid(0)
    mask = region.region_mask()
    occ_keys = occupancy.occupied_keys()
    # <= 1 cell away
    near = ndimage.binary_dilation(occupancy.occupied, np.ones((3, 3, 3), bool)) & mask
    # > 4 cells away
    far = mask & ~ndimage.binary_dilation(occupancy.occupied, np.ones((9, 9, 9), bool))
    assert near.any() and far.any()
    assert p[near].mean() > 10 * p[far].mean()
    assert np.all(p[far] == p[far][0]) and np.all(p[near] >= p[far][0])
    # a level-2 node that contains an occupied cell and lies fully in G* has value weight x 4^3
    k2 = np.unique(occ_keys >> 2, axis=0)
    full = [
        k
        for k in k2
        if mask[k[0] * 4 : k[0] * 4 + 4, k[1] * 4 : k[1] * 4 + 4, k[2] * 4 : k[2] * 4 + 4].all()
    ]
    assert full
    for k in full:
        assert b.values(2)[tuple(k)] == 100.0 * 64


def test_fill_height_adds_space_below_obstacles(region):
    top = box_surface_cloud((-0.2, -0.2, 0.5), (0.1, 0.1, 0.5))  # a thin table top at z = 0.5
    plain, filled = OccupancyOctree(region), OccupancyOctree(region, fill_below=True)
    plain.insert_point_cloud(top)
    filled.insert_point_cloud(top)
    under = region.world_to_grid(np.array([[-0.05, -0.05, 0.05]]))[0]
    p_plain = occupancy_prior(region, plain).prob(under)[0]
    p_filled = occupancy_prior(region, filled).prob(under)[0]
    assert p_filled > 5 * p_plain


def test_prior_then_update_keeps_prior_ratios_exactly(region, occupancy):
    b = occupancy_prior(region, occupancy)
    prior = b.values(0).copy()
    rng = np.random.default_rng(3)
    mask = region.region_mask()
    cand = np.argwhere(mask)
    obs = cand[rng.choice(cand.shape[0], 300, replace=False)]
    f = rng.choice([1e5, 0.1, 0.0], 300)
    b.update(obs, f)
    after = b.values(0)
    touched = np.zeros_like(mask)
    touched[obs[:, 0], obs[:, 1], obs[:, 2]] = True
    # untouched cells: values (hence ratios between them) unchanged, bit for bit
    assert np.array_equal(after[~touched], prior[~touched])
    # observed cells: prior x factor
    assert np.array_equal(
        after[obs[:, 0], obs[:, 1], obs[:, 2]], prior[obs[:, 0], obs[:, 1], obs[:, 2]] * f
    )
    i, j = np.argwhere(~touched & mask)[:2]
    r_prior = prior[tuple(i)] / prior[tuple(j)]
    assert b.prob(np.array([i]))[0] / b.prob(np.array([j]))[0] == pytest.approx(r_prior, rel=1e-15)


def test_boxes_prior_weights(region):
    b = boxes_prior(
        region,
        [((0.3, 0.2, 0.2), (0.2, 0.2, 0.2), 10.0), ((0.35, 0.25, 0.25), (0.1, 0.1, 0.1), 30.0)],
    )
    k_in = region.world_to_grid(
        np.array([[0.35, 0.25, 0.25], [0.25, 0.15, 0.15], [-0.4, -0.4, 0.1]])
    )[0]
    v = b.values(0)
    assert [v[tuple(k)] for k in k_in] == [30.0, 10.0, 1.0]
    with pytest.raises(InvalidInputError):
        boxes_prior(region, [])


def test_groundtruth_prior(region):
    b = groundtruth_prior(region, (0.25, -0.15, 0.35))
    k = region.world_to_grid(np.array([[0.25, -0.15, 0.35]]))[0]
    assert b.prob(k)[0] == 1.0 and b.normalizer == 1.0
    with pytest.raises(InvalidInputError):
        groundtruth_prior(region, (0.0, 0.0, 0.95))  # above the region box


def test_make_belief_dispatch(region, occupancy):
    ref_occ = occupancy_prior(region, occupancy).values(0)
    assert np.array_equal(make_belief(region, None, occupancy, True).values(0), ref_occ)
    assert np.array_equal(
        make_belief(region, None, occupancy, False).values(0), uniform_prior(region).values(0)
    )
    assert np.array_equal(
        make_belief(region, None, None, True).values(0), uniform_prior(region).values(0)
    )
    assert np.array_equal(
        make_belief(region, UniformPrior(), occupancy).values(0), uniform_prior(region).values(0)
    )
    b = make_belief(region, OccupancyPrior(level=1, weight=5.0), occupancy)
    assert np.array_equal(
        b.values(0), occupancy_prior(region, occupancy, level=1, weight=5.0).values(0)
    )
    b = make_belief(
        region,
        BoxesPrior(boxes=[PriorBox(center=(0.3, 0.2, 0.2), size=(0.2, 0.2, 0.2), weight=9.0)]),
    )
    assert b.values(0).max() == 9.0
    b = make_belief(region, GroundtruthPrior(position=(0.25, -0.15, 0.35)))
    assert b.normalizer == 1.0
    with pytest.raises(InvalidInputError):
        make_belief(region, OccupancyPrior(), None)
