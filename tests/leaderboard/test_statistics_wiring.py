"""The leaderboard's statistics on synthetic curves whose answers are known by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from ebo_bench import leaderboard as lb


def curves_frame(values: dict[tuple[str, str, int], list[float]]) -> pd.DataFrame:
    rows = [(agent, env, seed, u + 1, (u + 1) * 8192, v)
            for (agent, env, seed), curve in values.items() for u, v in enumerate(curve)]
    return pd.DataFrame(rows, columns=list(lb.CURVE_FIELDS))


def test_final_and_mean_over_training_per_seed():
    curves = curves_frame({("ppo-c0.2", "CartPole-v1", 0): [1.0, 2.0, 6.0],
                           ("ppo-c0.2", "CartPole-v1", 1): [3.0, 4.0, 8.0]})
    scores = lb.per_seed_scores(curves.sample(frac=1.0, random_state=1))  # row order must not matter
    assert scores["final"].tolist() == [6.0, 8.0]
    assert scores["mean"].tolist() == [3.0, 5.0]
    summary = lb.task_summary(scores).iloc[0]
    assert summary["final_mean"] == 7.0 and summary["auc_mean"] == 4.0
    assert summary["final_se"] == pytest.approx(np.std([6, 8], ddof=1) / math.sqrt(2))  # = 1
    assert summary["final_se"] == pytest.approx(1.0)


def test_bounds_normalisation_and_aggregates():
    # Two tasks; agent A scores the same normalised value v on every run, so IQM = mean = v.
    values = {}
    for seed in range(4):
        values[("ppo-c0.2", "CartPole-v1", seed)] = [250.0, 250.0]  # (250 - 0) / (500 - 0) = 0.5
        values[("ppo-c0.2", "Acrobot-v1", seed)] = [-300.0, -300.0]
        values[("ecppo-c0.2", "CartPole-v1", seed)] = [500.0, 500.0]  # 1.0
        values[("ecppo-c0.2", "Acrobot-v1", seed)] = [-100.0, -100.0]  # the best agent: the bound
    scores = lb.per_seed_scores(curves_frame(values))
    summary = lb.task_summary(scores)
    randoms = pd.DataFrame({"env": ["CartPole-v1", "Acrobot-v1"], "random_return": [0.0, -500.0],
                            "random_return_se": [0.0, 0.0], "episodes": [256, 256]})
    bounds = lb.normalisation_bounds(summary, randoms).set_index("env")
    assert bounds.loc["CartPole-v1", "high"] == 500.0 and bounds.loc["CartPole-v1", "high_kind"] == "analytic"
    assert bounds.loc["Acrobot-v1", "high"] == -100.0 and bounds.loc["Acrobot-v1", "high_kind"] == "best agent"
    assert bounds.loc["Acrobot-v1", "high_source"] == "ecppo-c0.2, final"
    matrices = lb.score_matrices(scores, bounds.reset_index(), ["ppo-c0.2", "ecppo-c0.2"],
                                 ["CartPole-v1", "Acrobot-v1"], "final")
    np.testing.assert_allclose(matrices["ppo-c0.2"], [[0.5, 0.5]] * 4)  # Acrobot (-300 + 500) / 400
    np.testing.assert_allclose(matrices["ecppo-c0.2"], np.ones((4, 2)))
    table = lb.aggregate_table(matrices, reps=50).set_index("agent")
    assert table.loc["ppo-c0.2", "iqm"] == pytest.approx(0.5)
    assert table.loc["ppo-c0.2", ["iqm_low", "iqm_high"]].tolist() == pytest.approx([0.5, 0.5])  # no spread
    assert table.loc["ppo-c0.2", "gap"] == pytest.approx(0.5) and table.loc["ecppo-c0.2", "gap"] == pytest.approx(0)
    poi = lb.improvement_table(matrices, reps=50).iloc[0]
    assert (poi["x"], poi["y"], poi["p"], poi["low"], poi["high"]) == ("ecppo-c0.2", "ppo-c0.2", 1.0, 1.0, 1.0)
    same = lb.improvement_table({"ecppo-c0.2": matrices["ppo-c0.2"], "ppo-c0.2": matrices["ppo-c0.2"]}, reps=10)
    assert same["p"].iloc[0] == 0.5  # ties count one half


def test_iqm_trims_a_quarter_of_the_pooled_scores():
    # 4 runs x 2 tasks = 8 scores 0..7: the 25%-trimmed mean keeps 2..5 -> 3.5; the mean would be 3.5 too,
    # so make the outliers large: the IQM ignores them.
    matrix = np.array([[0.0, 100.0], [2.0, 3.0], [4.0, 5.0], [-100.0, 7.0]])
    from ebo_bench.statistics import interquartile_mean

    assert interquartile_mean(matrix) == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))


def test_regret_and_grouping_by_best_baseline_clip():
    summary = pd.DataFrame([
        {"agent": a, "env": "CartPole-v1", "n": 2, "final_mean": v, "final_se": 0.0, "auc_mean": v, "auc_se": 0.0}
        for a, v in (("ppo-c0.1", 300.0), ("ppo-c0.2", 100.0), ("ppo-c0.4", 200.0), ("ecppo-c0.2", 400.0))])
    bounds = pd.DataFrame({"env": ["CartPole-v1"], "low": [0.0], "high": [500.0]})
    row = lb.regret_table(summary, bounds).iloc[0]
    assert row["best_baseline"] == "ppo-c0.1"  # more clipping helps the baseline here
    assert row["regret_ecppo"] == 100.0 and row["regret_ppo"] == 400.0 and row["relative_regret"] == 0.25


def test_wall_time_adds_resumed_segments():
    assert lb._wall_time([1.0, 2.0, 3.0]) == 3.0
    assert lb._wall_time([1.0, 2.0, 0.5, 1.5]) == 3.5  # interrupted at 2 s, resumed for 1.5 s


def test_best_agent_bound_is_a_final_score_and_must_stand_clear_of_random():
    # MountainCar-like: the metric's zeros before the first finished episode lift the mean over
    # training (-100) above every final score (-200); that mean is no achievable return.
    values = {("ppo-c0.2", "MountainCar-v0", s): [0.0, -200.0] for s in range(3)}
    values.update({("ppo-c0.2", "MetaMaze-misc", s): [7.0, 7.7] for s in range(3)})
    summary = lb.task_summary(lb.per_seed_scores(curves_frame(values)))
    randoms = pd.DataFrame({"env": ["MountainCar-v0", "MetaMaze-misc"], "random_return": [-200.0, 7.6],
                            "random_return_se": [0.0, 0.5], "episodes": [256, 256]})
    bounds = lb.normalisation_bounds(summary, randoms).set_index("env")
    assert bounds.loc["MountainCar-v0", "high"] == -200.0 and not bounds.loc["MountainCar-v0", "usable"]
    # 7.7 is above 7.6, but by less than 1.96 standard errors of the random estimate (0.98)
    assert bounds.loc["MetaMaze-misc", "high"] == pytest.approx(7.7) and not bounds.loc["MetaMaze-misc", "usable"]
    randoms.loc[1, "random_return_se"] = 0.01
    assert lb.normalisation_bounds(summary, randoms).set_index("env").loc["MetaMaze-misc", "usable"]
