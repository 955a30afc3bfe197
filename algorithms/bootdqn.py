"""Bootstrapped DQN (Osband et al., NeurIPS 2016) with randomized prior functions (Osband,
Aslanides, Cassirer, NeurIPS 2018), S seeds at once.

K members, each with a fixed random prior network ``p_k`` that is never trained:

    Q_k(s, a) = f_{theta_k}(s, a) + beta p_k(s, a)
    y_k = r + sigma_r z_k + gamma (1 - d) max_a' Q_{theta_k^-}(s', a')     (the prior enters the target too)
    L = sum_k mean_B m_k (Q_k(s, a) - y_k)^2,   m_k ~ Bernoulli(p), z_k ~ N(0, 1) drawn once per transition

and one member per episode acts greedily (Thompson sampling; per env, redrawn when that env's
episode ends).

In the paper's terms: ``p_target = (1/K) sum_k delta_{theta_k^-}`` with *paired* targets (member k
only ever bootstraps from target k); each member's fit is the mode of ``p(theta | D_k, theta_k^-)``
on its bootstrap-weighted, reward-perturbed data; ``eps_D`` is realised by the init, the prior,
the masks and the reward noise. ``--set target_selection=independent`` picks the bootstrap action
with an independent target member: the double-sample EBO, which removes the overestimation the
paper proves for Thompson sampling on the max operator (section 4); ``online`` gives Double-DQN
targets per member.

Defaults, with their sources (``shared/specs/value_agents.md`` section 3):

* classic control, bsuite and misc tasks: bsuite's JAX ``boot_dqn`` agent. MLP [50, 50] members
  with MLP [50, 50] priors, prior scale beta 5 (bsuite TF: 3), Adam 1e-3 per member, batch 128,
  replay 10k, 128 transitions before the first update, one update per env step, target copy every
  4 updates, mask probability 1 and no reward noise, epsilon 0. K = 10 rather than bsuite's 20,
  to halve the cost (the RPF paper's Atari agent and LMC-LSVI's use 10).
* MinAtar: our choice, no published BootDQN there: the MinAtar DQN's settings with K = 10
  members of its network (no shared torso) and prior scale 3, epsilon 0 after the random start.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from algorithms.dqn import DQN, MINATAR_DQN
from ebo_bench.deep.off_policy import ValueConfig, config_for_task, task_id_of

BSUITE_BOOTDQN = ValueConfig(hidden_size=50, ensemble_size=10, prior_scale=5.0, learning_rate=1e-3, batch_size=128,
                             replay_capacity=10_000, learning_starts=128, target_period=4, epsilon_start=0.0,
                             epsilon_end=0.0, target_coupling="paired", mask_prob=1.0, thompson=True)
MINATAR_BOOTDQN = MINATAR_DQN.replace(ensemble_size=10, prior_scale=3.0, epsilon_start=0.0, epsilon_end=0.0,
                                      epsilon_decay_steps=0, target_coupling="paired", thompson=True)
DEFAULTS = {"default": BSUITE_BOOTDQN, "minatar": MINATAR_BOOTDQN}


class BootDQN(DQN):
    """DQN's per-member targets and loss with K paired members, masks, reward noise and a
    Thompson-sampled member per episode: all of it lives in the shared pieces, configured here."""


def default_config(name: str, task_id: str, config: Any = None) -> ValueConfig:
    return config_for_task(DEFAULTS, task_id, {})


def bootdqn(make_env: Callable[[int], Any], seeds: Sequence[int], overrides: dict[str, Any] | None = None,
            device: str = "cpu") -> BootDQN:
    """BootDQN with randomized priors, bsuite's defaults (K = 10)."""
    return BootDQN(make_env, seeds, config_for_task(DEFAULTS, task_id_of(make_env), overrides or {}), device)
