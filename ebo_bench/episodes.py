"""Episode bookkeeping shared by every agent: the paper's learning-curve metric and the
returns of the episodes that finished, per seed and per update."""

from __future__ import annotations

from typing import Any

import numpy as np


class EpisodeStats:
    """Running returns of ``num_seeds x envs_per_seed`` envs (env ``i`` belongs to seed
    ``i // envs_per_seed``).

    The paper's metric is Gymnax's ``LogWrapper`` ``returned_episode_returns`` (the return of the
    last finished episode in each env, 0 before the first one ends, updated on the step that ends
    it) averaged over every env and step of an update, as the authors' ``process_out`` does.
    """

    # Set to also report each finished episode's return, in order ("episode_returns": per seed a
    # text of comma-separated returns, episodes ending on the same step in env order): what
    # bsuite's DeepSea analysis needs per episode, off by default (it grows the database).
    log_returns: bool = False

    def __init__(self, num_seeds: int, envs_per_seed: int):
        self.num_seeds, self.envs_per_seed = num_seeds, envs_per_seed
        self._log: list[list[float]] = [[] for _ in range(num_seeds)]
        n = num_seeds * envs_per_seed
        self.episode_return = np.zeros(n)
        self.returned_episode_return = np.zeros(n)
        self._metric_sum = np.zeros(n)
        self._finished_sum = np.zeros(n)
        self._finished_count = np.zeros(n, np.int64)
        self._steps = 0

    def start_update(self) -> None:
        self._metric_sum[:] = 0
        self._finished_sum[:] = 0
        self._finished_count[:] = 0
        self._steps = 0
        self._log = [[] for _ in range(self.num_seeds)]

    def step(self, reward: np.ndarray, done: np.ndarray) -> None:
        """Account one step: ``reward`` and ``done`` (terminated or truncated), shape ``(n,)``."""
        self.episode_return += reward
        if done.any():
            self.returned_episode_return[done] = self.episode_return[done]
            self._finished_sum[done] += self.episode_return[done]
            self._finished_count[done] += 1
            if self.log_returns:
                for i in np.flatnonzero(done):
                    self._log[i // self.envs_per_seed].append(float(self.episode_return[i]))
            self.episode_return[done] = 0.0
        self._metric_sum += self.returned_episode_return
        self._steps += 1

    def finish_update(self) -> dict[str, np.ndarray]:
        """Per-seed metrics of the steps since ``start_update``: ``paper_metric``,
        ``episode_return_mean`` (NaN when no episode finished), ``episodes_finished``."""
        per_seed = lambda a: a.reshape(self.num_seeds, self.envs_per_seed).sum(1)  # noqa: E731
        count = per_seed(self._finished_count)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_return = np.where(count > 0, per_seed(self._finished_sum) / np.maximum(count, 1), np.nan)
        metrics = {
            "paper_metric": per_seed(self._metric_sum) / (self._steps * self.envs_per_seed),
            "episode_return_mean": mean_return,
            "episodes_finished": count,
        }
        if self.log_returns:
            metrics["episode_returns"] = np.array([",".join(f"{r:.7g}" for r in log) for log in self._log])
        return metrics

    def state_dict(self) -> dict[str, Any]:
        return {"episode_return": self.episode_return.copy(),
                "returned_episode_return": self.returned_episode_return.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episode_return = np.array(state["episode_return"], dtype=np.float64)
        self.returned_episode_return = np.array(state["returned_episode_return"], dtype=np.float64)
