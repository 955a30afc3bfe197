"""Exploration: epsilon schedules, greedy actions with random tie-breaking, and the per-env
active member of Thompson sampling per episode.

All randomness comes in as uniforms drawn beforehand from each seed's own stream, so these are
pure functions and seed ``s`` acts the same whatever the other seeds do.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def linear_epsilon(step: int | np.ndarray, start: float, end: float, decay_steps: int, delay: int = 0):
    """``start`` until ``delay`` env steps, then linearly to ``end`` over ``decay_steps``, then
    ``end`` (the MinAtar DQN: 1 -> 0.1 over 100k frames after a 5k-frame start; bsuite: constant
    0.05, ``start == end``)."""
    if decay_steps <= 0:
        return np.where(np.asarray(step) < delay, start, end) if start != end else np.full_like(
            np.asarray(step, dtype=np.float64), end)
    fraction = np.clip((np.asarray(step, dtype=np.float64) - delay) / decay_steps, 0.0, 1.0)
    return start + fraction * (end - start)


def greedy_random_ties(q: Tensor, uniforms: Tensor) -> Tensor:
    """``argmax_a q[..., a]`` with ties broken uniformly at random (as bsuite's agents do; it
    matters on DeepSea, where every Q is equal at first). ``q`` [..., A], ``uniforms`` [...] in
    [0, 1) -> int64 [...]: the ``floor(u * n)``-th of the ``n`` maximal actions."""
    is_max = q == q.max(-1, keepdim=True).values
    count = is_max.sum(-1, keepdim=True)
    pick = (uniforms[..., None] * count).long().clamp_(max=count - 1)  # which of the maxima
    return ((is_max.cumsum(-1) > pick) & is_max).to(torch.int8).argmax(-1)


def epsilon_greedy(q: Tensor, epsilon: Tensor | float, coins: Tensor, random_actions: Tensor,
                   tie_uniforms: Tensor) -> Tensor:
    """A uniformly random action where ``coins < epsilon``, else the greedy one (random ties).
    ``random_actions``: int64 actions drawn uniformly beforehand, shaped like ``coins``."""
    greedy = greedy_random_ties(q, tie_uniforms)
    return torch.where(coins < epsilon, random_actions, greedy)


def pick_members(uniforms: Tensor, members: int) -> Tensor:
    """A member drawn uniformly from ``uniforms`` in [0, 1): ``floor(u * K)``."""
    return (uniforms * members).long().clamp_(max=members - 1)


def active_member_values(q: Tensor, active: Tensor) -> Tensor:
    """The values of each env's active member: ``q`` [S, K, E, A], ``active`` [S, E] -> [S, E, A]."""
    S, K, E, A = q.shape
    return q.gather(1, active.view(S, 1, E, 1).expand(S, 1, E, A))[:, 0]
