"""Moving average, t bands, final rates, IQM and probability of improvement on hand cases."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from pipeline.report import stats

# 3 seeds x 3 evaluations; smoothed (window 3, trailing):
#   seed 0: 0.1 0.4 0.7 -> 0.1 0.25 0.4
#   seed 1: 0.2 0.2 0.5 -> 0.2 0.2  0.3
#   seed 2: 0.3 0.6 0.6 -> 0.3 0.45 0.5
HAND = pd.DataFrame(
    {
        "algorithm": "hmaddpg",
        "seed": np.repeat([0, 1, 2], 3),
        "env_steps": np.tile([0, 10, 20], 3),
        "win_rate": [0.1, 0.4, 0.7, 0.2, 0.2, 0.5, 0.3, 0.6, 0.6],
    }
)
HALF = sps.t.ppf(0.975, 2) * 0.1 / np.sqrt(3)  # every column above has standard deviation 0.1


def test_moving_average_is_trailing_with_a_short_start():
    np.testing.assert_allclose(stats.moving_average([1, 2, 3, 4, 5]), [1, 1.5, 2, 3, 4])
    np.testing.assert_allclose(stats.moving_average([4, 8], window=3), [4, 6])
    np.testing.assert_allclose(stats.moving_average([1, 2, 3], window=1), [1, 2, 3])


def test_curve_is_the_mean_of_smoothed_seeds_with_a_student_t_band():
    c = stats.curves(HAND.sample(frac=1, random_state=0), ["algorithm"], bounds=None)  # row order must not matter
    assert list(c.columns) == ["algorithm", "env_steps", "mean", "ci_low", "ci_high", "seeds"]
    np.testing.assert_allclose(c["mean"], [0.2, 0.3, 0.4])
    np.testing.assert_allclose(
        c["ci_low"],
        np.array([0.2, 0.3, 0.4]) - [HALF, np.std([0.25, 0.2, 0.45], ddof=1) * sps.t.ppf(0.975, 2) / np.sqrt(3), HALF],
    )
    np.testing.assert_allclose(c["ci_high"][2], 0.4 + HALF)
    assert c["seeds"].tolist() == [3, 3, 3]


def test_band_is_clipped_to_rates_by_default():
    c = stats.curves(HAND, ["algorithm"])
    assert c["ci_low"][0] == 0.0 and 0.2 - HALF < 0  # raw low bound is negative
    np.testing.assert_allclose(c["ci_high"][0], 0.2 + HALF)


def test_one_seed_collapses_the_band_to_the_mean():
    c = stats.curves(HAND[HAND["seed"] == 1], ["algorithm"])
    np.testing.assert_allclose(c["mean"], [0.2, 0.2, 0.3])
    assert (c["ci_low"] == c["mean"]).all() and (c["ci_high"] == c["mean"]).all()
    assert c["seeds"].tolist() == [1, 1, 1]
    assert stats.t_interval([0.7]) == (0.7, 0.7, 0.7, 1)
    assert np.isnan(stats.t_interval([])[0])


def test_final_rate_is_the_mean_of_the_last_three_evaluations_per_seed():
    f = stats.final_rates(HAND, ["algorithm"], bounds=None)
    assert list(f.columns) == ["algorithm", "mean", "ci_low", "ci_high", "seeds"]
    np.testing.assert_allclose(f[["mean", "ci_low", "ci_high"]].to_numpy()[0], [0.4, 0.4 - HALF, 0.4 + HALF])
    assert int(f["seeds"].iloc[0]) == 3
    # it is the last point of the smoothed curve
    assert f["mean"].iloc[0] == pytest.approx(stats.curves(HAND, ["algorithm"])["mean"].iloc[-1])
    last = stats.final_rates(HAND, ["algorithm"], last_k=1)
    assert last["mean"].iloc[0] == pytest.approx((0.7 + 0.5 + 0.6) / 3)


def test_iqm_drops_the_outer_quarters():
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)
    assert stats.iqm([8, 1, 100, -50]) == pytest.approx(4.5)
    scores = {"a": [0, 1, 10, 2], "b": [3, 100, 4, 5]}
    assert stats.iqm_bootstrap(scores)[0] == pytest.approx(3.5)  # pooled: 0 1 | 2 3 4 5 | 10 100


def test_bootstrap_is_stratified_by_task():
    # Every task is constant, so a within-task resample never changes the pool: 0 0 1 1 -> IQM 0.5.
    # A pooled (unstratified) resample would move it.
    assert stats.iqm_bootstrap({"a": [0.0, 0.0], "b": [1.0, 1.0]}) == (0.5, 0.5, 0.5)


def test_bootstrap_is_deterministic_under_its_seed():
    rng = np.random.default_rng(3)
    scores = {(s, o): rng.random(5) for s in (3, 5, 10) for o in (False, True)}
    a = stats.iqm_bootstrap(scores)
    assert a == stats.iqm_bootstrap(scores)
    assert a[1] <= a[0] <= a[2] and a[1] < a[2]
    assert stats.iqm_bootstrap(scores, seed=1) != a
    other = {k: rng.random(5) for k in scores}
    p = stats.poi_bootstrap(scores, other)
    assert p == stats.poi_bootstrap(scores, other)
    assert p[1] <= p[0] <= p[2]


def test_probability_of_improvement_hand_cases():
    better = {"t1": [0.8, 0.9, 0.85], "t2": [0.6, 0.7]}
    worse = {"t1": [0.1, 0.2], "t2": [0.5, 0.55, 0.3]}
    assert stats.probability_of_improvement(better, worse) == 1.0
    assert stats.poi_bootstrap(better, worse) == (1.0, 1.0, 1.0)
    assert stats.probability_of_improvement(worse, better) == 0.0
    same = {"t1": [0.5, 0.5], "t2": [0.3]}
    assert stats.poi_bootstrap(same, same) == (0.5, 0.5, 0.5)
    # pairs: (1 > 2) no, (3 > 2) yes -> 0.5; (2 = 2) half, (3 > 2) yes -> 0.75; mean over tasks 0.625
    assert stats.probability_of_improvement({"a": [1, 3], "b": [2, 3]}, {"a": [2], "b": [2]}) == pytest.approx(0.625)
    # a task only one side has is left out; no common task -> NaN
    assert stats.probability_of_improvement({"a": [1], "z": [0]}, {"a": [0]}) == 1.0
    assert np.isnan(stats.probability_of_improvement({"a": [1]}, {"b": [0]}))


def test_poi_of_identical_distributions_is_one_half():
    x = {"a": [0.1, 0.2, 0.3], "b": [0.5, 0.6]}
    assert stats.probability_of_improvement(x, x) == pytest.approx(0.5)


def test_the_quantiles_and_the_trimmed_mean_are_scipy_stats_own_bit_for_bit():
    for p in (0.025, 0.5, 0.975, 0.995):
        assert stats.normal_quantile(p) == sps.norm.ppf(p)
        for df in (1, 2, 4, 29):
            assert stats.t_quantile(p, df) == sps.t.ppf(p, df)
    rng = np.random.default_rng(3)
    for shape, axis in (((7,), 0), ((40,), 0), ((1000, 13), 1), ((9, 6), 0)):
        a = rng.random(shape)
        assert np.array_equal(stats.trim_mean(a, 0.25, axis=axis), sps.trim_mean(a, 0.25, axis=axis))
    assert stats.trim_mean(np.arange(8), 0.25) == sps.trim_mean(np.arange(8), 0.25) == 3.5  # integers too


# ---- equivalence of two sets of seeds ----------------------------------------------------


def test_equivalence_is_welch_and_two_one_sided_tests():
    a, b = np.array([0.80, 0.85, 0.78, 0.83, 0.81]), np.array([0.79, 0.84, 0.82, 0.80, 0.86])
    e = stats.equivalence(a, b)
    welch = sps.ttest_ind(a, b, equal_var=False)
    assert e.verdict == "agrees" and (e.n_a, e.n_b) == (5, 5)
    assert e.difference == pytest.approx(a.mean() - b.mean())
    assert e.p_different == pytest.approx(welch.pvalue)
    # the TOST's p: the larger of the one-sided Welch tests against -0.10 and +0.10
    lower = sps.ttest_ind(a + 0.10, b, equal_var=False, alternative="greater").pvalue
    upper = sps.ttest_ind(a - 0.10, b, equal_var=False, alternative="less").pvalue
    assert e.p_equivalent == pytest.approx(max(lower, upper))
    # the 90% interval of the difference is inside the margin exactly when the TOST agrees
    half = sps.t.ppf(0.95, welch.df) * np.sqrt(a.var(ddof=1) / 5 + b.var(ddof=1) / 5)
    assert (e.low, e.high) == pytest.approx((e.difference - half, e.difference + half))
    assert -0.10 < e.low < e.high < 0.10 and 0.5 < e.power <= 1


def test_equivalence_differs_is_too_few_seeds_or_has_no_spread():
    a = np.array([0.80, 0.85, 0.78, 0.83, 0.81])
    assert stats.equivalence(a, a - 0.3).verdict == "differs"
    assert stats.equivalence(a[:1], a).verdict == "too few seeds"
    assert stats.equivalence(a[:1], a).power == 0.0
    # two seeds a side, spread wide: neither equivalence nor a difference is shown
    wide = stats.equivalence([0.2, 0.9], [0.3, 0.8])
    assert wide.verdict == "too few seeds" and wide.power < 0.5
    # no spread on either side: the difference is certain
    flat = stats.equivalence([1.0, 1.0], [0.95, 0.95])
    assert flat.verdict == "agrees" and (flat.p_equivalent, flat.p_different) == (0.0, 0.0)
    flat = stats.equivalence([1.0, 1.0], [0.5, 0.5])
    assert flat.verdict == "differs" and (flat.p_equivalent, flat.p_different) == (1.0, 0.0)
    assert stats.equivalence([0.0, 0.0], [0.0, 0.0]).p_different == 1.0
    # more seeds, more power at the same spread
    assert stats.equivalence(a[:3], a[:3]).power < stats.equivalence(a, a).power
