"""The location bootstrap (``jaxtrail.bootstrap``): against a brute-force resample, strata, errors."""

import numpy as np
import pytest

from jaxtrail import bootstrap


def _test_set(seed=0):
    rng = np.random.default_rng(seed)
    sizes = [5, 7, 3, 6, 4, 8]  # pairs per location; the last two are limited-view
    location = np.repeat(np.array([10, 11, 12, 13, 40, 41]), sizes)
    limited = np.isin(location, [40, 41])
    correct = rng.random((2, location.size)) < 0.7  # two methods
    return location, limited, correct


def test_replicates_match_a_brute_force_resample():
    location, limited, correct = _test_set()
    bs = bootstrap.location_bootstrap(location, limited, n_boot=50, seed=3)
    fast_all = bs.mean(correct)  # [B, 2]
    fast_basic = bs.mean(correct, ~limited)
    for b in range(50):
        # Concatenate the pairs of every drawn location, with repeats, and take plain means.
        rows = np.concatenate([np.flatnonzero(location == bs.locations[col]) for col in bs.draws[b]])
        np.testing.assert_allclose(fast_all[b], correct[:, rows].mean(axis=1), rtol=1e-12)
        basic_rows = rows[~limited[rows]]
        np.testing.assert_allclose(fast_basic[b], correct[:, basic_rows].mean(axis=1), rtol=1e-12)
        both_wrong = ~correct[0, rows] & ~correct[1, rows]
        np.testing.assert_allclose(bs.ratio(~correct[0] & ~correct[1], np.ones(location.size))[b], both_wrong.mean(), rtol=1e-12)


def test_each_replicate_keeps_the_strata_sizes_and_the_seed_fixes_it():
    location, limited, _ = _test_set()
    bs = bootstrap.location_bootstrap(location, limited, n_boot=200, seed=1)
    drawn_limited = np.isin(bs.locations[bs.draws], [40, 41])
    assert np.all(drawn_limited.sum(axis=1) == 2) and np.all((~drawn_limited).sum(axis=1) == 4)
    assert np.all(bs.weights.sum(axis=1) == 6)
    again = bootstrap.location_bootstrap(location, limited, n_boot=200, seed=1)
    np.testing.assert_array_equal(bs.draws, again.draws)
    assert not np.array_equal(bs.draws, bootstrap.location_bootstrap(location, limited, n_boot=200, seed=2).draws)


def test_alike_pairs_of_a_location_widen_the_interval_beyond_the_binomial_one():
    # 20 locations of 30 pairs, each location all right or all wrong: 600 pairs that carry
    # the information of 20. A binomial interval would be about +-4 points; this one is wider.
    location = np.repeat(np.arange(20), 30)
    correct = np.repeat(np.arange(20) % 4 != 0, 30)  # 75% of locations right
    lo, hi = bootstrap.interval(bootstrap.location_bootstrap(location, n_boot=2000).mean(correct))
    binomial = 2 * 1.96 * np.sqrt(0.75 * 0.25 / 600)
    assert lo < 0.75 < hi and hi - lo > 3 * binomial


def test_interval_is_the_percentile_interval():
    values = np.arange(1001, dtype=float)
    assert bootstrap.interval(values) == pytest.approx((25.0, 975.0))
    assert bootstrap.interval(np.array([np.nan, np.nan])) == (None, None)
    assert bootstrap.interval(np.array([np.nan, 1.0, 3.0]), level=0.0) == pytest.approx((2.0, 2.0))


def test_bad_inputs_raise_naming_the_problem():
    with pytest.raises(ValueError, match="non-empty"):
        bootstrap.location_bootstrap(np.array([], int))
    with pytest.raises(ValueError, match="two strata"):
        bootstrap.location_bootstrap(np.array([1, 1, 2]), np.array([True, False, False]))
    with pytest.raises(ValueError, match="n_boot"):
        bootstrap.location_bootstrap(np.array([1, 2]), n_boot=0)
    with pytest.raises(ValueError, match="stratum"):
        bootstrap.location_bootstrap(np.array([1, 2]), np.array([True]))
