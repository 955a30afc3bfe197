"""DQN (Mnih et al., Nature 2015) and Double DQN (van Hasselt, Guez, Silver, AAAI 2016), S seeds at once.

One Q-network ``Q_theta`` and a target copy ``theta^-``, refreshed every C gradient updates:

    y = r + gamma (1 - d) max_a' Q_{theta^-}(s', a')                        (DQN)
    y = r + gamma (1 - d) Q_{theta^-}(s', argmax_a' Q_theta(s', a'))         (Double DQN)
    L(theta) = mean_B h(Q_theta(s, a) - y),   h = squared error (bsuite) or Huber (MinAtar)

In the paper's terms (section 3) DQN is the degenerate EBO: ``p_target`` is a Dirac at
``theta^-``, inference is a point estimate and ``eps_D = 0``, i.e. plain Bellman iteration. Double
DQN selects the bootstrap action with a different parameter, the point-mass analogue of the
double-sample EBO.

Defaults, with their sources (``shared/specs/value_agents.md`` section 3, read in the code):

* classic control, bsuite and misc tasks: bsuite's JAX ``dqn`` agent. MLP [64, 64] (Haiku's
  truncated-normal fan-in init), Adam 1e-3, batch 32, replay 10k, 100 transitions before the
  first update, one update per env step, target copy every 4 updates, epsilon 0.05 fixed,
  gamma 0.99, squared loss, random tie-breaking.
* MinAtar: the MinAtar paper's DQN (``examples/dqn.py``). Conv16 3x3 -> FC128, centered RMSprop
  (lr 2.5e-4, alpha 0.95, eps 0.01), batch 32, replay 100k, 5,000 uniformly random frames first,
  one update per frame, target copy every 1,000 updates, epsilon 1 -> 0.1 over 100k frames after
  the start, Huber loss.

One difference from bsuite: its target network starts from its own random init until the first
copy; here it starts as a copy of the online network (four updates later they agree anyway).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from ebo_bench.deep.off_policy import ValueAgent, ValueConfig, config_for_task, task_id_of
from ebo_bench.deep.targets import bootstrap_values, couple, td_target

BSUITE_DQN = ValueConfig(hidden_size=64, learning_rate=1e-3, batch_size=32, replay_capacity=10_000,
                         learning_starts=100, target_period=4, epsilon_start=0.05, epsilon_end=0.05)
MINATAR_DQN = ValueConfig(network="conv", hidden_size=128, optimizer="rmsprop", learning_rate=2.5e-4,
                          optimizer_eps=0.01, batch_size=32, replay_capacity=100_000, learning_starts=5_000,
                          random_warmup=True, target_period=1_000, loss="huber", epsilon_start=1.0,
                          epsilon_end=0.1, epsilon_decay_steps=100_000)
DEFAULTS = {"default": BSUITE_DQN, "minatar": MINATAR_DQN}


def td_loss(q_sa: Tensor, y: Tensor, kind: str) -> Tensor:
    """``h(Q(s, a) - y)`` elementwise: ``squared`` or ``huber`` (smooth L1 with delta 1)."""
    if kind == "huber":
        return F.smooth_l1_loss(q_sa, y, reduction="none")
    return (q_sa - y).square()


class DQN(ValueAgent):
    """DQN, or Double DQN with ``target_selection="online"``; over K members the targets and
    the loss are per member (BootDQN builds on this)."""

    def td_targets(self, batch: dict[str, Tensor]) -> Tensor:
        """``y_k = r + gamma^n (1 - d) Q'_k(s', a*)`` per member ``[S, K, B]``: ``Q'_k`` is the
        target member the rule couples with ``k``, ``a*`` the argmax of the rule's selector."""
        rule = self.rule
        with torch.no_grad():
            target_q = self.target.values(batch["next_obs"])  # [S, K, B, A]
            S, K, B, A = target_q.shape
            draws = lambda: self.draw_uniforms("targets", (K, B))  # noqa: E731
            evaluate = couple(target_q, rule.coupling, draws() if rule.coupling == "independent" else None)
            if rule.selection == "online":
                select = self.online.values(batch["next_obs"])
            elif rule.selection == "independent":  # the double-sample EBO: a* from an independent draw
                select = couple(target_q, "independent", draws())
            else:
                select = evaluate
            reward = batch["reward"][:, None, :]
            if "noise" in batch:  # per-member reward perturbation, drawn when the transition was stored
                reward = reward + self.config.reward_noise * batch["noise"].permute(0, 2, 1)
            return td_target(reward, batch["discount"][:, None, :], bootstrap_values(evaluate, select))

    def loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """``sum_k mean_B m_k h(Q_k(s, a) - y_k)`` per seed: each member's own mean loss (with K
        independent Adams this is bsuite's per-member optimisation), masked by the bootstrap mask."""
        y = self.td_targets(batch)
        q = self.online.values(batch["obs"])  # [S, K, B, A]
        S, K, B, A = q.shape
        q_sa = q.gather(-1, batch["action"].view(S, 1, B, 1).expand(S, K, B, 1))[..., 0]
        losses = td_loss(q_sa, y, self.config.loss)
        if "mask" in batch:
            losses = losses * batch["mask"].permute(0, 2, 1)
        return losses.mean(2).sum(1), {"q_mean": q_sa.detach().mean((1, 2))}


def default_config(name: str, task_id: str, config: Any = None) -> ValueConfig:
    """``dqn``'s or ``double-dqn``'s configuration on ``task_id`` with no overrides."""
    overrides = {"target_selection": "online"} if name == "double-dqn" else {}
    return config_for_task(DEFAULTS, task_id, overrides)


def dqn(make_env: Callable[[int], Any], seeds: Sequence[int], overrides: dict[str, Any] | None = None,
        device: str = "cpu") -> DQN:
    """DQN with bsuite's (or, on MinAtar, the MinAtar paper's) defaults."""
    return DQN(make_env, seeds, config_for_task(DEFAULTS, task_id_of(make_env), overrides or {}), device)


def double_dqn(make_env: Callable[[int], Any], seeds: Sequence[int], overrides: dict[str, Any] | None = None,
               device: str = "cpu") -> DQN:
    """Double DQN: DQN whose bootstrap action is the online network's argmax."""
    overrides = {"target_selection": "online", **(overrides or {})}
    return DQN(make_env, seeds, config_for_task(DEFAULTS, task_id_of(make_env), overrides), device)
