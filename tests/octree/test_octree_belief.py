"""OctreeBelief: exactness against a dense reference, sampling, export, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from genmos.errors import InvalidInputError, InvalidKeyError
from genmos.octree import OctreeBelief


def dense_levels(ground: np.ndarray) -> list[np.ndarray]:
    """Brute-force reference pyramid: level l = sum over each (2^l)^3 block."""
    S = ground.shape[0]
    out = []
    for lev in range(S.bit_length()):
        s, r = S >> lev, 1 << lev
        out.append(ground.reshape(s, r, s, r, s, r).sum(axis=(1, 3, 5)))
    return out


def snapshot(b: OctreeBelief):
    return [a.copy() for a in b.levels], b._log2_scale


def assert_same_state(b: OctreeBelief, snap) -> None:
    levels, scale = snap
    assert b._log2_scale == scale
    for a, c in zip(b.levels, levels):
        assert np.array_equal(a, c)


def assert_matches_reference(b: OctreeBelief, ref: np.ndarray) -> None:
    """Every level's prob equals the reference within 1e-9; parents are sums of children."""
    ref_levels = dense_levels(ref)
    total = ref.sum()
    for lev, r in enumerate(ref_levels):
        np.testing.assert_allclose(b.prob_grid(lev), r / total, rtol=0, atol=1e-9)
    # the normalizer is the sum of the stored ground values, and each parent the sum of its children
    assert b.normalizer == pytest.approx(b.levels[0].sum(), rel=1e-12)
    for lev in range(1, b.max_level + 1):
        np.testing.assert_allclose(
            b.levels[lev], dense_levels(b.levels[0])[lev], rtol=1e-12, atol=0
        )


def run_random_updates(size: int, seed: int, n_updates: int = 40) -> None:
    rng = np.random.default_rng(seed)
    mask = rng.random((size,) * 3) < 0.6
    mask[0, 0, 0] = True
    b = OctreeBelief(size, mask)
    ref = mask.astype(np.float64)
    choices = np.array([0.0, 1e5, 1.0, 0.5, 2.0, 1e-3, 0.1])
    rejected = 0
    for _ in range(n_updates):
        n = int(rng.integers(1, size**3 // 2 + 2))
        keys = rng.integers(0, size, (n, 3))
        factors = rng.choice(choices, n) * rng.uniform(0.5, 1.5, n)
        lin = (keys[:, 0] * size + keys[:, 1]) * size + keys[:, 2]
        new = ref.ravel().copy()
        np.multiply.at(new, lin, factors)
        if new.sum() == 0:
            snap = snapshot(b)
            with pytest.raises(InvalidInputError):
                b.update(keys, factors)
            assert_same_state(b, snap)
            rejected += 1
            continue
        b.update(keys, factors)
        # keep the reference normalized (1e5 powers overflow)
        ref = (new / new.sum()).reshape(ref.shape)
        assert_matches_reference(b, ref)


@pytest.mark.parametrize("size", [4, 8])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_against_dense_reference(size, seed):
    run_random_updates(size, seed)


@settings(max_examples=25, deadline=None)
@given(
    size=st.sampled_from([2, 4, 8]),
    seed=st.integers(0, 2**31 - 1),
)
def test_exact_against_dense_reference_property(size, seed):
    run_random_updates(size, seed, n_updates=10)


def test_small_updates_touch_only_paths_and_stay_exact():
    # few keys on a big grid use the sparse parent refresh path
    b = OctreeBelief(32)
    ref = np.ones((32, 32, 32))
    rng = np.random.default_rng(5)
    for _ in range(20):
        keys = rng.integers(0, 32, (7, 3))
        f = rng.choice([0.0, 1e5, 0.3], 7)
        b.update(keys, f)
        np.multiply.at(ref.ravel(), (keys[:, 0] * 32 + keys[:, 1]) * 32 + keys[:, 2], f)
    assert_matches_reference(b, ref)


def test_initial_values_default_and_mask():
    mask = np.zeros((4, 4, 4), dtype=bool)
    mask[1:3, :, 0] = True
    b = OctreeBelief(4, mask)
    assert b.normalizer == 8.0
    assert np.array_equal(b.values(0), mask.astype(float))
    assert b.prob(np.array([[1, 0, 0], [0, 0, 0]])).tolist() == [1 / 8, 0.0]
    assert b.prob(np.array([[0, 0, 0]]), level=2)[0] == 1.0
    with pytest.raises(InvalidInputError):
        OctreeBelief(4, np.zeros((4, 4, 4), dtype=bool))  # zero mass


def test_duplicate_keys_multiply_once_per_occurrence():
    b = OctreeBelief(4)
    b.update(np.array([[1, 1, 1], [1, 1, 1], [2, 2, 2]]), np.array([2.0, 3.0, 0.5]))
    v = b.values(0)
    assert v[1, 1, 1] == 6.0 and v[2, 2, 2] == 0.5 and v[0, 0, 0] == 1.0
    assert b.normalizer == 64 - 2 + 6.5


def test_no_underflow_or_overflow_under_repeated_updates():
    b = OctreeBelief(8)
    all_keys = np.argwhere(np.ones((8, 8, 8), dtype=bool))
    target = np.array([[3, 4, 5]])
    for _ in range(300):  # alpha = 1e5 on one cell: 1e1500 unscaled
        b.update(target, 1e5)
    assert np.isfinite(b.normalizer) and 2.0**-500 <= b.normalizer <= 2.0**500
    assert b.prob(target)[0] == pytest.approx(1.0, abs=1e-12)
    for _ in range(300):  # uniform shrinking keeps the distribution
        b.update(all_keys, 1e-5)
    assert b.prob(target)[0] == pytest.approx(1.0, abs=1e-12)
    # unscaled mass: (1e1500 + 511) * 1e-1500 = 1 (+ 5e-1498)
    assert b.log_normalizer == pytest.approx(0.0, abs=1e-6)
    # beta = 0 everywhere but one cell, repeatedly
    b2 = OctreeBelief(8)
    rest = all_keys[~(all_keys == [0, 0, 0]).all(axis=1)]
    b2.update(rest, 0.0)
    b2.update(rest, 0.0)
    assert b2.prob(np.array([[0, 0, 0]]))[0] == 1.0 and b2.normalizer == 1.0


def test_update_that_zeroes_everything_is_rejected_and_state_unchanged():
    b = OctreeBelief(4)
    b.update(np.array([[0, 0, 0]]), 5.0)
    snap = snapshot(b)
    all_keys = np.argwhere(np.ones((4, 4, 4), dtype=bool))
    with pytest.raises(InvalidInputError, match="zero"):
        b.update(all_keys, 0.0)
    assert_same_state(b, snap)


@pytest.mark.parametrize(
    "keys, factors, err",
    [
        (np.array([[0, 0, 4]]), np.array([1.0]), InvalidKeyError),
        (np.array([[-1, 0, 0]]), np.array([1.0]), InvalidKeyError),
        (np.array([[0.0, 0.0, 0.0]]), np.array([1.0]), InvalidInputError),  # float keys
        (np.array([[0, 0]]), np.array([1.0]), InvalidInputError),  # wrong shape
        (np.array([[0, 0, 0]]), np.array([np.nan]), InvalidInputError),
        (np.array([[0, 0, 0]]), np.array([np.inf]), InvalidInputError),
        (np.array([[0, 0, 0]]), np.array([-1.0]), InvalidInputError),
        (np.array([[0, 0, 0], [1, 1, 1]]), np.array([1.0]), InvalidInputError),  # length mismatch
    ],
)
def test_bad_update_input_raises_and_leaves_state(keys, factors, err):
    b = OctreeBelief(4)
    b.update(np.array([[1, 2, 3]]), 7.0)
    snap = snapshot(b)
    with pytest.raises(err):
        b.update(keys, factors)
    assert_same_state(b, snap)


def test_bad_queries_raise():
    b = OctreeBelief(8)
    with pytest.raises(InvalidKeyError):
        b.prob(np.array([[4, 0, 0]]), level=1)
    with pytest.raises(InvalidInputError):
        b.prob(np.array([[0, 0, 0]]), level=4)
    with pytest.raises(InvalidInputError):
        b.sample(10, level=-1)
    with pytest.raises(InvalidInputError):
        OctreeBelief(6)
    with pytest.raises(InvalidInputError):
        OctreeBelief(4, np.ones((8, 8, 8), dtype=bool))


def nontrivial_belief(size: int, seed: int) -> OctreeBelief:
    rng = np.random.default_rng(seed)
    mask = rng.random((size,) * 3) < 0.7
    b = OctreeBelief(size, mask)
    keys = np.argwhere(np.ones((size,) * 3, dtype=bool))
    b.update(keys, rng.choice([0.0, 0.5, 1.0, 3.0, 10.0], keys.shape[0]))
    return b


@pytest.mark.parametrize("size", [4, 8])
@pytest.mark.parametrize("level", [0, 1])
def test_sampling_chi_square(size, level):
    b = nontrivial_belief(size, seed=size + level)
    rng = np.random.default_rng(1234 + size * 10 + level)
    n = 40000 if size == 4 else 200000
    keys = b.sample(n, level=level, rng=rng)
    s = size >> level
    assert keys.shape == (n, 3) and keys.min() >= 0 and keys.max() < s
    counts = np.bincount((keys[:, 0] * s + keys[:, 1]) * s + keys[:, 2], minlength=s**3)
    p = b.prob_grid(level).ravel()
    assert counts[p == 0].sum() == 0  # zero-probability nodes are never drawn
    nz = p > 0
    _, pvalue = stats.chisquare(counts[nz], n * p[nz] / p[nz].sum())
    assert pvalue > 1e-3


def test_sampling_is_seeded_and_root_level():
    b = nontrivial_belief(8, seed=3)
    a = b.sample(100, rng=np.random.default_rng(7))
    c = b.sample(100, rng=np.random.default_rng(7))
    assert np.array_equal(a, c)
    assert np.array_equal(
        b.sample(5, level=3, rng=np.random.default_rng(0)), np.zeros((5, 3), dtype=np.int64)
    )
    assert b.sample(0).shape == (0, 3)


def test_top_k_and_above():
    b = OctreeBelief(4)
    b.update(np.array([[0, 0, 1], [3, 3, 3], [2, 1, 0]]), np.array([5.0, 9.0, 0.0]))
    keys, probs = b.top_k(2)
    assert keys.tolist() == [[3, 3, 3], [0, 0, 1]]
    np.testing.assert_allclose(probs, np.array([9.0, 5.0]) / (61 + 14))
    keys, probs = b.above(5.0 / 75 - 1e-12)
    assert keys.tolist() == [[3, 3, 3], [0, 0, 1]]
    # top_k never returns zero-probability nodes; ties by linear index
    k_all, p_all = b.top_k(1000)
    assert k_all.shape[0] == 63 and (p_all > 0).all()
    assert k_all[2].tolist() == [0, 0, 0]
    keys1, probs1 = b.top_k(1, level=2)
    assert keys1.tolist() == [[0, 0, 0]] and probs1[0] == pytest.approx(1.0)


def test_serialization_round_trip_and_copy():
    b = nontrivial_belief(8, seed=11)
    for _ in range(100):
        b.update(np.array([[1, 2, 3]]), 1e5)
    data = b.to_bytes()
    b2 = OctreeBelief.from_bytes(data)
    assert_same_state(b2, snapshot(b))
    assert b2.log_normalizer == pytest.approx(b.log_normalizer)
    assert len(OctreeBelief(64).to_bytes()) < 64**3  # compact: far below 8 bytes per cell
    c = b.copy()
    c.update(np.array([[1, 2, 3]]), 0.5)
    assert not np.array_equal(c.levels[0], b.levels[0])
    with pytest.raises(InvalidInputError):
        OctreeBelief.from_bytes(b"nope")
    with pytest.raises(InvalidInputError):
        OctreeBelief.from_bytes(data[:20])


def test_incremental_parents_bitwise_equal_to_a_fresh_pyramid():
    # sparse (scattered keys) and block (compact keys) refresh paths give the pyramid a rebuild gives
    b = OctreeBelief(32)
    rng = np.random.default_rng(9)
    for t in range(30):
        if t % 2:
            keys = rng.integers(0, 32, (5, 3))  # scattered: sparse path
        else:
            keys = rng.integers(0, 6, (300, 3)) + rng.integers(0, 26, 3)  # compact: block path
        b.update(keys, rng.choice([0.0, 1e5, 0.37, 3.1], keys.shape[0]))
    fresh = OctreeBelief(32, values=b.levels[0])
    for a, c in zip(b.levels, fresh.levels):
        assert np.array_equal(a, c)


class _AlmostOneRng:
    """A Generator stand-in whose uniforms are the largest double below 1."""

    def random(self, shape):
        return np.full(shape, np.nextafter(1.0, 0.0))


def test_sampling_with_uniforms_at_the_top_never_picks_a_zero_cell():
    values = np.zeros((4, 4, 4))
    values[0, 0, 0] = 3.0
    values[1, 1, 0] = 1e-3  # the last nonzero child of its parent; children after it are zero
    b = OctreeBelief(4, values=values)
    keys = b.sample(10, rng=_AlmostOneRng())
    assert (keys == [1, 1, 0]).all()


def test_tiny_factors_on_a_small_root_do_not_underflow():
    # the root may sit anywhere in [2^-500, 2^500]; a factor of 1e-200 on every cell of a belief whose
    # root is 2^-499 would underflow to zero mass unless the pyramid is rescaled first
    b = OctreeBelief(8)
    all_keys = np.argwhere(np.ones((8, 8, 8), dtype=bool))
    b.update(all_keys, 2.0**-508)
    assert b.normalizer == 2.0**-499
    f = np.full(all_keys.shape[0], 1e-200)
    f[0] = 3e-200
    b.update(all_keys, f)
    ref = np.ones(512)
    ref[0] = 3.0
    np.testing.assert_allclose(b.prob_grid(0).ravel(), ref / ref.sum(), rtol=1e-12, atol=0)
    assert b.log_normalizer == pytest.approx(np.log(514.0) - 508 * np.log(2) - 200 * np.log(10), rel=1e-12)


@pytest.mark.parametrize("factor", [2.0**900, 1e-200])
def test_rejected_update_after_a_forced_rescale_leaves_state_bitwise(factor):
    # a zero-mass update that also carries an extreme factor (on a zero cell) rescales first;
    # the rejection must still restore the pyramid and scale exactly
    values = np.zeros((4, 4, 4))
    values[1, 2, 3] = 3.0
    b = OctreeBelief(4, values=values)
    b.update(np.array([[1, 2, 3]]), 2.0**480 if factor > 1 else 2.0**-480)
    snap = snapshot(b)
    with pytest.raises(InvalidInputError, match="zero"):
        b.update(np.array([[1, 2, 3], [0, 0, 0]]), np.array([0.0, factor]))
    assert_same_state(b, snap)
