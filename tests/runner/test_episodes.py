"""The paper's curve metric: Gymnax LogWrapper's returned_episode_returns averaged over envs and steps."""

from __future__ import annotations

import numpy as np

from ebo_bench.episodes import EpisodeStats
from ebo_bench.seeding import env_seeds, stream_seed


def test_paper_metric_by_hand():
    # 2 seeds x 2 envs, 4 steps. Seed 0: env 0 ends an episode of return 3 at step 1 (rewards 1, 2),
    # env 1 never ends. Seed 1: env 2 ends episodes at steps 0 and 3 (returns 5 and 1 + 1 + 2 = 4),
    # env 3 at step 2 (1 + 2 + 3 = 6).
    stats = EpisodeStats(num_seeds=2, envs_per_seed=2)
    stats.start_update()
    rewards = np.array([[1, 1, 5, 1], [2, 1, 1, 2], [1, 1, 1, 3], [1, 1, 2, 1]], dtype=float)
    dones = np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], dtype=bool)
    for reward, done in zip(rewards, dones, strict=True):
        stats.step(reward, done)
    metrics = stats.finish_update()
    # returned_episode_returns per step (0 until an env's first episode ends, updated on the step
    # that ends it): env 0: 0, 3, 3, 3; env 1: 0, 0, 0, 0; env 2: 5, 5, 5, 4; env 3: 0, 0, 6, 6.
    np.testing.assert_allclose(metrics["paper_metric"], [(9 + 0) / 8, (19 + 12) / 8])
    np.testing.assert_array_equal(metrics["episodes_finished"], [1, 3])
    np.testing.assert_allclose(metrics["episode_return_mean"], [3.0, (5 + 6 + 4) / 3])
    # The next update carries the last finished returns over; a seed with no finished episode has NaN.
    stats.start_update()
    stats.step(np.zeros(4), np.zeros(4, bool))
    metrics = stats.finish_update()
    np.testing.assert_allclose(metrics["paper_metric"], [3 / 2, (4 + 6) / 2])
    assert np.isnan(metrics["episode_return_mean"]).all() and (metrics["episodes_finished"] == 0).all()


def test_seed_streams_depend_on_the_seed_only():
    assert env_seeds([3], 2) == [3 * 2**20, 3 * 2**20 + 1]
    assert env_seeds([0, 3], 2)[2:] == env_seeds([3], 2)
    assert stream_seed(3, "actions") == stream_seed(3, "actions") != stream_seed(3, "minibatches")
    assert stream_seed(3, "actions") != stream_seed(4, "actions")
