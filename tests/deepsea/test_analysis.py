"""bsuite's DeepSea analysis against hand-built cumulative bad-episode series whose answers are
worked out in the comments (criterion: first logged e with total_bad(e) / e < 0.9)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ebo_bench.deepsea.analysis import (
    Solution,
    bad_flags_from_returns,
    cumulative_bad,
    deadline,
    find_solution,
    ladder_score,
    logged_episodes,
    runs_from_frame,
    score_interval,
    scores_table,
    solutions_table,
    solved_in_time,
)

BSUITE_SCHEDULE = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 14, 17, 20, 25, 30, 40, 50, 60, 70, 80, 90, 100, 120, 140, 170,
                   200, 250, 300, 400, 500, 600, 700, 800, 900, 1000, 1200, 1400, 1700, 2000, 2500, 3000, 4000, 5000,
                   6000, 7000, 8000, 9000, 10000]


def bad_then_good(k: int, n: int = 10_000) -> np.ndarray:
    """Every one of the first ``k`` episodes bad, none after: total_bad(e) = min(e, k), so the
    ratio k / e first drops below 0.9 at the first e > k / 0.9."""
    return np.minimum(np.arange(1, n + 1), k)


def test_the_logging_schedule_is_bsuites():
    assert logged_episodes().tolist() == BSUITE_SCHEDULE
    assert logged_episodes(150).tolist() == BSUITE_SCHEDULE[:25]  # ..., 120, 140
    assert logged_episodes(1).tolist() == [1]


def test_deadlines():
    assert deadline(10) == 1124 and deadline(12) == 4196 and deadline(14) == 16484


@pytest.mark.parametrize(("k", "solved_at"), [
    (899, 1000),   # 899 / 999 < 0.9 first at 999 unquantised; the next logged episode is 1,000
    (900, 1200),   # 900 / 1000 = 0.9 is not below: first at 1001, logged at 1,200
    (990, 1200),   # first at 1101, logged at 1,200
    (1800, 2500),  # first at 2001
    (3599, 4000),  # first at 3999
    (3600, 5000),  # first at 4001
    (8000, 9000),  # first at 8889
])
def test_solved_at_the_next_logged_episode(k, solved_at):
    assert find_solution(bad_then_good(k)) == Solution(True, solved_at, True)


def test_never_below_is_unsolved_at_the_last_logged_episode():
    assert find_solution(bad_then_good(9000)) == Solution(False, 10_000, True)  # 9000/10000 = 0.9, not below
    assert find_solution(bad_then_good(10_000, 12_000)) == Solution(False, 10_000, True)  # rows past 10k dropped
    # A run that ends early unsolved (150 episodes, all bad) is unfinished, at its last logged episode.
    assert find_solution(np.arange(1, 151)) == Solution(False, 140, False)


def test_a_good_first_episode_solves_at_episode_one():
    # total_bad(1) / 1 = 0 < 0.9: bsuite declares it solved at once.
    assert find_solution(np.r_[0, np.arange(1, 500)]) == Solution(True, 1, True)


def test_a_dip_between_logged_episodes_is_not_seen():
    # Bad at 1-90, good at 91-100 (90/100 = 0.9: not below), bad at 101-108, good at 109-110
    # (98/109 = 0.899 and 98/110 = 0.891: below, but neither is logged), bad from 111 on
    # (108/120 = 0.9 at the next logged episode, rising after): bsuite never sees it solved.
    flags = np.ones(400, np.int64)
    flags[90:100] = 0
    flags[108:110] = 0
    counts = cumulative_bad(flags)
    assert find_solution(counts, num_episodes=400, episodes=np.arange(1, 401)) == Solution(True, 109, True)
    assert find_solution(counts, num_episodes=400) == Solution(False, 400, True)
    # Bad at 1-10 but good at 11 and 13: 11/13 = 0.846 is below at 13 (unlogged) and 12/14 = 0.857 at 14.
    flags = np.ones(40, np.int64)
    flags[[10, 12]] = 0
    assert find_solution(cumulative_bad(flags), episodes=np.arange(1, 41)) == Solution(True, 13, True)
    assert find_solution(cumulative_bad(flags)) == Solution(True, 14, True)


@pytest.mark.parametrize(("size", "k", "counts"), [
    (10, 899, True),     # solved at logged 1,000 < 1,124
    (10, 900, False),    # solved at logged 1,200: past 1,124 although the ratio crossed at 1,001
    (10, 1000, False),   # 1000/1112 < 0.9 at 1,112 < 1,124 unquantised; logged at 1,200
    (12, 3599, True),    # solved at logged 4,000 < 4,196
    (12, 3600, False),   # solved at logged 5,000 > 4,196 (unquantised 4,001 would count)
    (14, 8000, True),    # any solve counts from N = 14 (deadline 16,484 > 10,000)
    (50, 8000, True),
    (14, 9000, False),   # never solved
])
def test_the_quantisation_edge_cases_of_the_deadline(size, k, counts):
    assert solved_in_time(size, find_solution(bad_then_good(k))) is counts


def test_unquantised_n10_would_count_where_bsuite_does_not():
    solution = find_solution(bad_then_good(1000), episodes=np.arange(1, 10_001))
    assert solution == Solution(True, 1112, True) and solved_in_time(10, solution)


def test_score_is_the_fraction_of_sizes_solved_in_time():
    runs = {("bootdqn", 10, 0): bad_then_good(899), ("bootdqn", 12, 0): bad_then_good(3600),
            ("bootdqn", 14, 0): bad_then_good(8000), ("dqn", 10, 0): bad_then_good(9000),
            ("dqn", 12, 0): bad_then_good(9000), ("dqn", 14, 0): bad_then_good(9000)}
    table = solutions_table(runs)
    assert table["in_time"].tolist() == [True, False, True, False, False, False]
    assert table["episode"].tolist() == [1000, 5000, 9000, 10000, 10000, 10000]
    scores = scores_table(table, reps=200).set_index("agent")
    assert scores.loc["bootdqn", "score"] == pytest.approx(2 / 3) and scores.loc["dqn", "score"] == 0.0
    assert scores.loc["bootdqn", "size_list"] == "10-14 step 2" and scores.loc["bootdqn", "unfinished"] == 0
    # One seed per size: no interval to speak of.
    assert (scores.loc["bootdqn", "low"], scores.loc["bootdqn", "high"]) == pytest.approx((2 / 3, 2 / 3))


def test_score_interval_over_seeds():
    # Size 10: seeds solve in time 1 of 2 (mean 0.5); size 12: 2 of 2 (1). Score (0.5 + 1) / 2 = 0.75.
    # A bootstrap draw of size 10's two seeds has mean 0, 0.5 or 1 with probability 1/4, 1/2, 1/4,
    # so the score is 0.5, 0.75 or 1 with those probabilities: the 95% interval is [0.5, 1].
    in_time = {10: [True, False], 12: [True, True]}
    assert ladder_score(in_time) == 0.75
    assert score_interval(in_time, reps=4000, seed=3) == (0.75, 0.5, 1.0)
    assert score_interval(in_time, reps=50, seed=1) == score_interval(in_time, reps=50, seed=1)  # seeded


def test_runs_from_a_long_frame_by_flags_or_counts():
    flags = (np.arange(1, 1201) <= 899).astype(int)  # bad for the first 899 episodes
    frame = pd.DataFrame({"agent": "bootdqn", "size": 10, "seed": 0, "episode": np.arange(1, 1201), "bad": flags})
    runs = runs_from_frame(frame)
    assert list(runs) == [("bootdqn", 10, 0)]
    assert find_solution(runs[("bootdqn", 10, 0)]) == Solution(True, 1000, True)
    counted = runs_from_frame(frame.assign(total_bad=np.cumsum(flags)).drop(columns="bad"))
    np.testing.assert_array_equal(counted[("bootdqn", 10, 0)], runs[("bootdqn", 10, 0)])


def test_bad_flags_from_deterministic_returns():
    assert bad_flags_from_returns([0.99, -0.005, 0.0, 0.993]).tolist() == [0, 1, 1, 0]


@pytest.mark.parametrize(("call", "message"), [
    (lambda: cumulative_bad([0, 2, 1]), "bad flags must be 0 or 1 per episode, got 2"),
    (lambda: cumulative_bad([]), "non-empty 1-D"),
    (lambda: find_solution([0, 1, 3]), "rise by 0 or 1 per episode from 0, but goes from 1 to 3 at episode 3"),
    (lambda: find_solution([2, 3]), "goes from 0 to 2 at episode 1"),
    (lambda: find_solution([0.5, 1]), "whole counts"),
    (lambda: deadline(0), "size must be a whole number >= 1, got 0"),
    (lambda: deadline(10.5), "size must be a whole number >= 1, got 10.5"),
    (lambda: logged_episodes(0), "num_episodes must be a whole number >= 1, got 0"),
    (lambda: ladder_score({}), "no sizes"),
    (lambda: score_interval({10: [True]}, reps=0), "reps must be a whole number >= 1, got 0"),
    (lambda: runs_from_frame(pd.DataFrame({"agent": ["a"], "size": [10], "seed": [0], "episode": [1]})),
     "needs columns agent, size, seed, episode and bad or total_bad"),
    (lambda: runs_from_frame(pd.DataFrame({"agent": "a", "size": 10, "seed": 0, "episode": [1, 3], "bad": [1, 1]})),
     r"run a size 10 seed 0: episodes must be 1, 2, ..., n without gaps or repeats, got \[1, 3\]"),
    (lambda: runs_from_frame(pd.DataFrame({"agent": "a", "size": 0, "seed": 0, "episode": [1], "bad": [1]})),
     "size must be a whole number >= 1, got 0"),
])
def test_bad_input_names_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()
