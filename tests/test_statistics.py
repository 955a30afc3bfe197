"""The leaderboard statistics on inputs whose answers are known in closed form."""

import numpy as np
import pytest

from ebo_bench import statistics as st


def test_iqm_is_the_mean_of_the_middle_half_of_all_scores_pooled():
    # 8 pooled scores 1..8: the middle half is 3, 4, 5, 6.
    scores = np.array([[1, 5], [2, 6], [3, 7], [4, 8]], dtype=float)
    assert st.interquartile_mean(scores) == pytest.approx(4.5)
    # An outlier in the tails does not move it.
    scores[3, 1] = 1e6
    assert st.interquartile_mean(scores) == pytest.approx(4.5)


def test_mean_median_and_optimality_gap():
    scores = np.array([[0.0, 1.0, 2.0], [0.0, 1.0, 0.0]])
    assert st.mean_score(scores) == pytest.approx((0 + 1 + 1) / 3)
    assert st.median_score(scores) == pytest.approx(1.0)
    # min(s, 1): [[0, 1, 1], [0, 1, 0]] -> mean 0.5; the score of 2 earns nothing above 1.
    assert st.optimality_gap(scores) == pytest.approx(0.5)


def test_probability_of_improvement_known_cases():
    low = np.zeros((5, 3))
    high = np.ones((5, 3))
    assert st.probability_of_improvement(high, low) == 1.0
    assert st.probability_of_improvement(low, high) == 0.0
    assert st.probability_of_improvement(low, low) == 0.5  # identical: all ties
    # One task: x = [1, 3], y = [2]: x beats y in 1 of 2 pairs.
    assert st.probability_of_improvement(np.array([[1.0], [3.0]]), np.array([[2.0]])) == 0.5
    # Matches scipy's Mann-Whitney U / (n_x n_y) per task, averaged over tasks.
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(7, 4)), rng.normal(0.3, size=(9, 4))
    from scipy.stats import mannwhitneyu

    expected = np.mean([mannwhitneyu(x[:, m], y[:, m]).statistic / (7 * 9) for m in range(4)])
    assert st.probability_of_improvement(x, y) == pytest.approx(expected)


def test_stratified_bootstrap_keeps_every_task():
    # Task 0 always scores 0, task 1 always 1: a stratified resample's mean is exactly 0.5
    # every time (an unstratified one would not be).
    scores = np.column_stack([np.zeros(10), np.ones(10)])
    point, low, high = st.stratified_bootstrap_ci(scores, st.mean_score, reps=200)
    assert point == low == high == 0.5


def test_bootstrap_interval_brackets_the_point_narrows_with_runs_and_is_reproducible():
    rng = np.random.default_rng(1)
    few, many = rng.normal(size=(5, 3)), rng.normal(size=(200, 3))
    p, lo, hi = st.stratified_bootstrap_ci(few, st.interquartile_mean, reps=500, seed=3)
    assert lo <= p <= hi
    assert (lo, hi) == st.stratified_bootstrap_ci(few, st.interquartile_mean, reps=500, seed=3)[1:]
    _, lo2, hi2 = st.stratified_bootstrap_ci(many, st.interquartile_mean, reps=500, seed=3)
    assert hi2 - lo2 < (hi - lo) / 2
    # The 95% interval of the mean of N(0, 1) x 200 x 3 has half-width about 1.96 / sqrt(600).
    _, lo3, hi3 = st.stratified_bootstrap_ci(many, st.mean_score, reps=2000)
    assert (hi3 - lo3) / 2 == pytest.approx(1.96 / np.sqrt(600), rel=0.2)


def test_probability_of_improvement_interval_and_profile():
    x, y = np.ones((6, 2)), np.zeros((6, 2))
    assert st.probability_of_improvement_ci(x, y, reps=100) == (1.0, 1.0, 1.0)
    scores = np.array([[0.0, 0.5], [1.0, 1.5]])
    profile, low, high = st.performance_profile(scores, np.array([-1.0, 0.25, 1.0, 2.0]), reps=100)
    np.testing.assert_allclose(profile, [1.0, 0.75, 0.25, 0.0])
    assert (low <= profile).all() and (profile <= high).all()


def test_normalisation_and_errors():
    np.testing.assert_allclose(st.min_max_normalise([10.0, 500.0], 10.0, 500.0), [0.0, 1.0])
    assert st.mean_and_standard_error([1.0, 3.0]) == (2.0, pytest.approx(1.0))
    assert st.mean_and_standard_error([4.0]) == (4.0, 0.0)
    with pytest.raises(ValueError, match="high > low"):
        st.min_max_normalise(1.0, 2.0, 2.0)
    with pytest.raises(ValueError, match="shape"):
        st.interquartile_mean(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        st.mean_score(np.array([[np.nan]]))
