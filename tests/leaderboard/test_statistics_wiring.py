"""The leaderboard's statistics on synthetic curves whose answers are known by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from ebo_bench.leaderboard import bounds as lb_bounds
from ebo_bench.leaderboard import loading as lb_loading
from ebo_bench.leaderboard import scores as lb


def curves_frame(values: dict[tuple[str, str, int], list[float]]) -> pd.DataFrame:
    rows = [(agent, env, seed, u + 1, (u + 1) * 8192, v)
            for (agent, env, seed), curve in values.items() for u, v in enumerate(curve)]
    return pd.DataFrame(rows, columns=list(lb_loading.CURVE_FIELDS))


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


def randoms_frame(returns: dict[str, tuple[float, float]]) -> pd.DataFrame:
    return pd.DataFrame({"env": list(returns), "random_return": [v[0] for v in returns.values()],
                         "random_return_se": [v[1] for v in returns.values()], "episodes": 256})


def curve_bounds_frame(means: dict[str, tuple[float, float]], layout: tuple[int, int, int] = (64, 128, 4)
                       ) -> pd.DataFrame:
    """Random-policy curve bounds of one cell layout (envs, steps per env, updates) per task."""
    return pd.DataFrame({"env": list(means), "random_mean": [v[0] for v in means.values()],
                         "random_mean_se": [v[1] for v in means.values()], "num_envs": layout[0],
                         "steps_per_env": layout[1], "updates": layout[2]})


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
    randoms = randoms_frame({"CartPole-v1": (0.0, 0.0), "Acrobot-v1": (-500.0, 0.0)})
    bounds = lb.normalisation_bounds(summary, randoms).set_index("env")
    assert bounds.loc["CartPole-v1", "high_final"] == 500.0
    assert bounds.loc["CartPole-v1", "high_final_kind"] == "analytic optimum"
    assert bounds.loc["Acrobot-v1", "high_final"] == -100.0
    assert bounds.loc["Acrobot-v1", "high_final_kind"] == "best agent in this table"
    assert bounds.loc["Acrobot-v1", "high_final_source"] == "ecppo-c0.2, final"
    matrices = lb.score_matrices(scores, bounds.reset_index(), ["ppo-c0.2", "ecppo-c0.2"],
                                 ["CartPole-v1", "Acrobot-v1"], "final")
    np.testing.assert_allclose(matrices["ppo-c0.2"], [[0.5, 0.5]] * 4)  # Acrobot (-300 + 500) / 400
    np.testing.assert_allclose(matrices["ecppo-c0.2"], np.ones((4, 2)))
    table = lb.aggregate_table(matrices, reps=50).set_index("agent")
    assert table.loc["ppo-c0.2", "iqm"] == pytest.approx(0.5)
    assert table.loc["ppo-c0.2", ["iqm_low", "iqm_high"]].tolist() == pytest.approx([0.5, 0.5])  # no spread
    assert table.loc["ppo-c0.2", "gap"] == pytest.approx(0.5) and table.loc["ecppo-c0.2", "gap"] == pytest.approx(0)
    poi = lb.improvement_table({"final": matrices}, [("ecppo-c0.2", "ppo-c0.2")], reps=50).iloc[0]
    assert (poi["x"], poi["y"], poi["p_final"], poi["low_final"], poi["high_final"]) == \
        ("ecppo-c0.2", "ppo-c0.2", 1.0, 1.0, 1.0)
    same = lb.improvement_table({"final": {"ecppo-c0.2": matrices["ppo-c0.2"], "ppo-c0.2": matrices["ppo-c0.2"]}},
                                [("ecppo-c0.2", "ppo-c0.2")], reps=10)
    assert same["p_final"].iloc[0] == 0.5  # ties count one half


def test_mean_over_training_normalised_by_bounds_of_the_same_metric():
    """Synthetic curves whose answer is known: a run that retraces the random policy's paper-metric
    curve scores 0, the best agent 1, one halfway between them 0.5 - although every curve starts
    at the metric's 0 and every episode return here is negative."""
    random_curve = [0.0, -150.0, -150.0, -150.0]  # 0 until the first episode ends, as a run records it
    best_curve = [0.0, -50.0, -50.0, -50.0]
    half_curve = [0.0, -100.0, -100.0, -100.0]
    values = {}
    for seed in range(3):
        values[("ppo-c0.2", "Acrobot-v1", seed)] = random_curve
        values[("ppo-c0.4", "Acrobot-v1", seed)] = half_curve
        values[("ecppo-c0.2", "Acrobot-v1", seed)] = best_curve
    scores = lb.per_seed_scores(curves_frame(values))
    summary = lb.task_summary(scores)
    randoms = randoms_frame({"Acrobot-v1": (-200.0, 1.0)})  # an episode return: no run's mean is near it
    curve = curve_bounds_frame({"Acrobot-v1": (float(np.mean(random_curve)), 0.5)})
    bounds = lb.normalisation_bounds(summary, randoms, curve).set_index("env")
    assert bounds.loc["Acrobot-v1", "low_mean"] == -112.5 and bounds.loc["Acrobot-v1", "high_mean"] == -37.5
    assert bounds.loc["Acrobot-v1", "high_mean_source"] == "ecppo-c0.2, mean over training"
    matrices = lb.score_matrices(scores, bounds.reset_index(), ["ppo-c0.2", "ppo-c0.4", "ecppo-c0.2"],
                                 ["Acrobot-v1"], "mean")
    np.testing.assert_allclose(matrices["ppo-c0.2"], 0.0)
    np.testing.assert_allclose(matrices["ppo-c0.4"], 0.5)
    np.testing.assert_allclose(matrices["ecppo-c0.2"], 1.0)
    # The old definition, (mean - random episode return) / (best final - random return), put the
    # random-like run at (-112.5 + 200) / (-50 + 200) = 0.58: an artifact of mixing two quantities.
    missing = lb.normalisation_bounds(summary, randoms, curve.iloc[:0], {"Acrobot-v1": "its data is missing"})
    assert not missing["usable_mean"].iloc[0] and missing["mean_note"].iloc[0] == "its data is missing"


def test_random_policy_curve_matches_mountain_car_by_hand():
    """MountainCar: -1 per step, a random policy never reaches the flag in its first episodes, so
    every episode lasts the 200-step limit and returns -200. An env's metric is 0 on steps 0-198
    and -200 from step 199 on (the step that ends the first episode): update 1 (steps 0-127) 0,
    update 2 (128-255) -200 x 57/128 = -89.0625, update 3 -200; the mean over 3 updates -96.354..."""
    mean, error = lb_bounds.random_policy_curve("MountainCar-v0", 3, num_envs=4)
    assert mean == pytest.approx((0.0 - 200.0 * 57 / 128 - 200.0) / 3) and error == pytest.approx(0.0)


def test_nan_run_is_reported_not_averaged_around():
    # Seed 1 breaks at its last update: pandas' last/mean would quietly take update 2's value.
    values = {("ppo-c0.2", "CartPole-v1", 0): [10.0, 20.0, 30.0],
              ("ppo-c0.2", "CartPole-v1", 1): [10.0, 20.0, math.nan]}
    curves = curves_frame(values)
    scores = lb.per_seed_scores(curves).set_index("seed")
    assert scores.loc[0, "final"] == 30.0 and scores.loc[0, "mean"] == 20.0
    assert math.isnan(scores.loc[1, "final"]) and math.isnan(scores.loc[1, "mean"])
    summary = lb.task_summary(scores.reset_index()).iloc[0]
    assert math.isnan(summary["final_mean"]) and summary["nan_seeds"] == 1
    bad = lb.nan_runs(curves)
    assert bad.to_dict("records") == [{"agent": "ppo-c0.2", "env": "CartPole-v1", "seed": 1, "nan_updates": 1,
                                       "first_nan_update": 3}]


def test_challengers_pair_with_their_baseline_family_by_settings():
    cells = pd.DataFrame({"agent": ["ppo-c0.1", "ppo-c0.2", "ppo-c0.4", "ecppo-c0.1", "ecppo-c0.2",
                                    "laplace-ecppo-c0.2"],
                          "algo": ["ppo", "ppo", "ppo", "ecppo", "ecppo", "laplace-ecppo"],
                          "clip_eps": [0.1, 0.2, 0.4, 0.1, 0.2, 0.2]})
    family = ["ppo-c0.1", "ppo-c0.2", "ppo-c0.4"]
    assert lb.comparisons(cells) == [("ecppo-c0.1", "ppo-c0.1", family), ("ecppo-c0.2", "ppo-c0.2", family),
                                     ("laplace-ecppo-c0.2", "ppo-c0.2", family)]
    # A challenger whose settings no baseline shares is compared with the family but paired with none.
    lone = cells.iloc[[0, 4]].reset_index(drop=True)
    assert lb.comparisons(lone) == [("ecppo-c0.2", None, ["ppo-c0.1"])]


def test_iqm_trims_a_quarter_of_the_pooled_scores():
    # 4 runs x 2 tasks = 8 scores 0..7: the 25%-trimmed mean keeps 2..5 -> 3.5; the mean would be 3.5 too,
    # so make the outliers large: the IQM ignores them.
    matrix = np.array([[0.0, 100.0], [2.0, 3.0], [4.0, 5.0], [-100.0, 7.0]])
    from ebo_bench.statistics import interquartile_mean

    assert interquartile_mean(matrix) == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))


def scores_frame(per_agent: dict[str, list[tuple[float, float]]], env: str = "CartPole-v1") -> pd.DataFrame:
    """Per agent its seeds' (final, mean over training)."""
    return pd.DataFrame([{"agent": a, "env": env, "seed": s, "final": f, "mean": m}
                         for a, runs in per_agent.items() for s, (f, m) in enumerate(runs)])


FAMILY = ["ppo-c0.1", "ppo-c0.2", "ppo-c0.4"]


def test_appendix_regret_by_hand():
    """Appendix B: the best baseline has the highest *final* performance (here c=0.4, final 300,
    although c=0.1 has the larger area); G* = its area, 200; R = G* - area: ECPPO 200 - 180 = 20,
    PPO c=0.2 200 - 150 = 50; relative regret 20 / 50 = 0.4."""
    runs = {"ppo-c0.1": [(250.0, 220.0)] * 3, "ppo-c0.2": [(100.0, 150.0)] * 3, "ppo-c0.4": [(300.0, 200.0)] * 3,
            "ecppo-c0.2": [(280.0, 180.0)] * 3}
    row = lb.regret_table(scores_frame(runs), [("ecppo-c0.2", "ppo-c0.2", FAMILY)], reps=50).iloc[0]
    assert row["best_baseline"] == "ppo-c0.4" and row["g_star"] == 200.0
    assert row["regret_challenger"] == 20.0 and row["regret_reference"] == 50.0
    assert row["relative_regret"] == pytest.approx(0.4)
    assert (row["low"], row["high"]) == pytest.approx((0.4, 0.4)) and row["undefined_share"] == 0.0  # no spread


def test_appendix_regret_undefined_when_the_reference_is_the_best_baseline():
    runs = {"ppo-c0.1": [(250.0, 220.0)] * 2, "ppo-c0.2": [(400.0, 150.0)] * 2, "ppo-c0.4": [(300.0, 200.0)] * 2,
            "ecppo-c0.2": [(280.0, 180.0)] * 2}
    row = lb.regret_table(scores_frame(runs), [("ecppo-c0.2", "ppo-c0.2", FAMILY)], reps=20).iloc[0]
    assert row["best_baseline"] == "ppo-c0.2" and row["regret_reference"] == 0.0
    assert math.isnan(row["relative_regret"]) and math.isnan(row["low"]) and row["undefined_share"] == 1.0


def test_appendix_regret_interval_reselects_the_best_baseline_per_sample():
    # c=0.4's seeds straddle c=0.1's final (250): its mean, 255, makes it the best baseline (ratio
    # 0.4), but a bootstrap sample with 3 or 4 of its 210s (5/16 of them) has a mean below 250, so
    # c=0.1 is that sample's best baseline, G* = 220 and the ratio (220 - 180) / (220 - 150) = 4/7.
    runs = {"ppo-c0.1": [(250.0, 220.0)] * 4, "ppo-c0.2": [(100.0, 150.0)] * 4,
            "ppo-c0.4": [(210.0, 200.0), (300.0, 200.0), (210.0, 200.0), (300.0, 200.0)],
            "ecppo-c0.2": [(280.0, 180.0)] * 4}
    row = lb.regret_table(scores_frame(runs), [("ecppo-c0.2", "ppo-c0.2", FAMILY)], reps=400).iloc[0]
    assert row["best_baseline"] == "ppo-c0.4" and row["relative_regret"] == pytest.approx(0.4)
    assert row["low"] == pytest.approx(0.4) and row["high"] == pytest.approx(40 / 70)


def test_wall_time_adds_resumed_segments():
    assert lb_loading.wall_time([1.0, 2.0, 3.0]) == 3.0
    assert lb_loading.wall_time([1.0, 2.0, 0.5, 1.5]) == 3.5  # interrupted at 2 s, resumed for 1.5 s


def test_best_agent_bound_is_a_final_score_and_must_stand_clear_of_random():
    # MountainCar-like: the metric's zeros before the first finished episode lift the mean over
    # training (-100) above every final score (-200); that mean is no achievable return.
    values = {("ppo-c0.2", "MountainCar-v0", s): [0.0, -200.0] for s in range(3)}
    values.update({("ppo-c0.2", "MetaMaze-misc", s): [7.0, 7.7] for s in range(3)})
    summary = lb.task_summary(lb.per_seed_scores(curves_frame(values)))
    randoms = pd.DataFrame({"env": ["MountainCar-v0", "MetaMaze-misc"], "random_return": [-200.0, 7.6],
                            "random_return_se": [0.0, 0.5], "episodes": [256, 256]})
    bounds = lb.normalisation_bounds(summary, randoms).set_index("env")
    assert bounds.loc["MountainCar-v0", "high_final"] == -200.0 and not bounds.loc["MountainCar-v0", "usable_final"]
    # 7.7 is above 7.6, but by less than 1.96 standard errors of the random estimate (0.98)
    assert bounds.loc["MetaMaze-misc", "high_final"] == pytest.approx(7.7)
    assert not bounds.loc["MetaMaze-misc", "usable_final"]
    randoms.loc[1, "random_return_se"] = 0.01
    assert lb.normalisation_bounds(summary, randoms).set_index("env").loc["MetaMaze-misc", "usable_final"]
    # An agent equal to a deterministic random policy is not above it, whatever float rounding says.
    assert not lb.clearly_above(-194.90266393442627 + 3e-14, -194.90266393442627, 3.6e-15)


def test_value_agents_pair_with_their_baseline_by_their_name_settings():
    cells = pd.DataFrame({"agent": ["dqn", "dqn+gamma=0.9", "bootdqn", "bootdqn+gamma=0.9", "ppo-c0.2", "ecppo-c0.2"],
                          "algo": ["dqn", "dqn", "bootdqn", "bootdqn", "ppo", "ecppo"],
                          "clip_eps": [math.nan, math.nan, math.nan, math.nan, 0.2, 0.2]})
    pairs = {x: ref for x, ref, _ in lb.comparisons(cells)}
    assert pairs == {"bootdqn": "dqn", "bootdqn+gamma=0.9": "dqn+gamma=0.9", "ecppo-c0.2": "ppo-c0.2"}


def test_mean_bound_of_each_cells_own_layout():
    """PPO (64 envs x 128 steps) and a value agent (1 env x 8192 steps) on one task: each is
    normalised by the random policy's curve measured with its own layout."""
    values = {}
    for seed in range(3):
        values[("ppo-c0.2", "Acrobot-v1", seed)] = [-100.0] * 4
        values[("bootdqn", "Acrobot-v1", seed)] = [-300.0] * 4
        values[("dqn", "Acrobot-v1", seed)] = [-50.0] * 4
    scores = lb.per_seed_scores(curves_frame(values))
    summary = lb.task_summary(scores)
    randoms = randoms_frame({"Acrobot-v1": (-500.0, 1.0)})
    curve = pd.concat([curve_bounds_frame({"Acrobot-v1": (-150.0, 0.5)}, (64, 128, 4)),
                       curve_bounds_frame({"Acrobot-v1": (-450.0, 0.5)}, (1, 8192, 4))], ignore_index=True)
    bounds = lb.normalisation_bounds(summary, randoms, curve)
    row = bounds.iloc[0]
    assert math.isnan(row["low_mean"])
    assert row["mean_lows"] == {(64, 128, 4): (-150.0, 0.5), (1, 8192, 4): (-450.0, 0.5)}
    cells = pd.DataFrame({"agent": ["ppo-c0.2", "bootdqn", "dqn"], "env": "Acrobot-v1", "num_envs": [64, 1, 1],
                          "steps_per_env": [128, 8192, 8192], "num_updates": 4})
    matrices = lb.score_matrices(scores, bounds, ["ppo-c0.2", "bootdqn", "dqn"], ["Acrobot-v1"], "mean", cells)
    np.testing.assert_allclose(matrices["ppo-c0.2"], 0.5)  # (-100 + 150) / (-50 + 150)
    np.testing.assert_allclose(matrices["bootdqn"], 0.375)  # (-300 + 450) / (-50 + 450)
    np.testing.assert_allclose(matrices["dqn"], 1.0)


def test_leave_out_rule_counts_the_upper_bounds_own_error():
    # Best agent 1.0 ± 0.6 over seeds, random 0 ± 0.1: 1.0 > 1.96 x 0.1 but not > 1.96 x hypot(0.1, 0.6) = 1.19.
    assert lb.clearly_above(1.0, 0.0, 0.1)
    assert not lb.clearly_above(1.0, 0.0, 0.1, 0.6)
    values = {("ppo-c0.2", "MetaMaze-misc", s): [v] for s, v in enumerate([0.0, 1.0, 2.0])}  # mean 1, se 0.577
    summary = lb.task_summary(lb.per_seed_scores(curves_frame(values)))
    bounds = lb.normalisation_bounds(summary, randoms_frame({"MetaMaze-misc": (0.0, 0.1)})).set_index("env")
    assert not bounds.loc["MetaMaze-misc", "usable_final"]
