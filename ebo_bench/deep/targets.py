"""Targets: how a TD target draws from the distribution over target values (the target rule)
and the contraction it applies (the return estimator, the paper's ``B_D``).

The EBO of the paper maps a distribution P over target Q-values to ``Law(B_D(Q') + eps_D)``,
``Q' ~ P``. Every agent here draws ``Q'`` from its target distribution with a ``TargetRule``:

* ``coupling``: which target member member ``k``'s target reads. ``paired``: target ``k``
  (BootDQN, ECPPO: member ``k`` only ever sees its own target network); ``independent``: a target
  member drawn uniformly per transition (the literal ``Q' ~ P``); ``mean``: the mean over target
  members (one member: DQN's Dirac target).
* ``selection``: which values choose the bootstrap action ``a*``. ``same``: the evaluating target
  itself (``max_a Q'(s', a)``); ``online``: the online member (Double DQN, van Hasselt et al.
  2016); ``independent``: an independent draw of the online distribution, the paper's
  double-sample EBO, which removes the overestimation of Thompson sampling's max (section 4).

Shapes: S seeds, K members, B transitions, A actions. Every function works on whole batches.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

COUPLINGS = ("paired", "independent", "mean")
SELECTIONS = ("same", "online", "independent")


@dataclasses.dataclass(frozen=True)
class TargetRule:
    coupling: str = "paired"
    selection: str = "same"

    def __post_init__(self) -> None:
        if self.coupling not in COUPLINGS:
            raise ValueError(f"target coupling={self.coupling!r} is not one of {list(COUPLINGS)}")
        if self.selection not in SELECTIONS:
            raise ValueError(f"target selection={self.selection!r} is not one of {list(SELECTIONS)}")


def couple(target_q: Tensor, coupling: str, uniforms: Tensor | None = None) -> Tensor:
    """The target values each online member reads: ``[S, K, B, A] -> [S, K, B, A]``.

    ``uniforms`` ``[S, K, B]`` in [0, 1) pick the member for ``independent``."""
    if coupling == "paired":
        return target_q
    if coupling == "mean":
        return target_q.mean(1, keepdim=True).expand_as(target_q)
    S, K, B, A = target_q.shape
    member = (uniforms * K).long().clamp_(max=K - 1)  # [S, K, B]
    index = member[..., None].expand(S, K, B, A)
    return target_q.gather(1, index)


def bootstrap_values(evaluate: Tensor, select: Tensor) -> Tensor:
    """``Q_eval(s', argmax_a Q_select(s', a))``: ``[S, K, B, A]`` twice -> ``[S, K, B]``. With
    ``select is evaluate`` this is ``max_a Q_eval(s', a)``."""
    if select is evaluate:
        return evaluate.max(-1).values
    return evaluate.gather(-1, select.argmax(-1, keepdim=True))[..., 0]


def expected_values(evaluate: Tensor, policy: Tensor) -> Tensor:
    """``sum_a pi(a | s') Q_eval(s', a)``: the bootstrap of policy evaluation (expected SARSA);
    ``policy`` broadcasts against ``evaluate`` [S, K, B, A]."""
    return (evaluate * policy).sum(-1)


def td_target(rewards: Tensor, discounts: Tensor, bootstrap: Tensor) -> Tensor:
    """``y = r + discount * bootstrap``: the one-step (or n-step, with the n-step reward sum and
    ``gamma^n``) Bellman target. ``discounts`` is 0 where the episode terminated (no bootstrap),
    ``gamma^n`` otherwise (a truncation bootstraps, when the agent asks for it)."""
    return rewards + discounts * bootstrap


def generalized_advantages(
    rewards: Tensor, values: Tensor, next_values: Tensor, terminated: Tensor, done: Tensor,
    gamma: float, gae_lambda: float,
) -> Tensor:
    """GAE (Schulman et al. 2016) by a reverse scan over the leading time axis.

    ``delta_t = r_t + gamma (1 - terminated_t) V(s'_t) - V(s_t)`` and
    ``A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}``, with ``A_T = 0``.

    Parameters
    ----------
    rewards, terminated, done : [T, ...]
        ``terminated``: no bootstrap from the successor; ``done``: the episode ended here (the
        trace is cut). PureJaxRL on Gymnax 0.0.x has ``terminated = done``.
    values, next_values : [T, ...]
        ``V(s_t)`` and the value of the true successor ``s'_t`` (``V(s_{t+1})`` except where
        an episode ended, where it is ignored, or bootstraps a truncation). Broadcasting lets
        one reward sequence serve K critic members (rewards ``[T, S, 1, E]`` against values
        ``[T, S, K, E]``), each member with its own values.
    """
    not_terminated = 1.0 - terminated.to(values.dtype)
    not_done = 1.0 - done.to(values.dtype)
    deltas = rewards + gamma * not_terminated * next_values - values
    decay = gamma * gae_lambda * not_done
    advantages = torch.empty_like(deltas)
    running = torch.zeros_like(deltas[0])
    for t in range(deltas.shape[0] - 1, -1, -1):
        running = deltas[t] + decay[t] * running
        advantages[t] = running
    return advantages

