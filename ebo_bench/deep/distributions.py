"""Distributions over Q (or over V: one action), the paper's ``P`` and ``p_target``.

* ``Ensemble``: K members ``Q_k = f_k + beta p_k``, each with an optional fixed randomized prior
  network ``p_k`` (Osband et al. 2018) that is never trained and enters online and target values
  alike. K = 1 without a prior is a point estimate (a Dirac: DQN, PPO's critic).
  ``target_copy()`` gives ``p_target``: the members' own parameters copied, the prior shared;
  ``copy_from(online, tau)`` is the paper's copy step ``p_target <- p_main`` (hard, or Polyak).
* ``DiagonalLaplace``: a diagonal Gaussian posterior over a network's parameters from a Fisher
  EMA (Laplace-ECPPO's critic; EVE's posterior).

Shapes: S seeds, K members, B inputs, A actions; ``values(obs)`` is ``[S, K, B, A]``.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from ebo_bench.deep.nets import ACTIVATIONS, StackedMLP


class Ensemble:
    """K members over S seeds: ``values(obs) = net(obs) + prior_scale * prior(obs)``.

    ``net`` and ``prior`` are stacked networks of the same architecture (``StackedMLP`` or
    ``StackedConvNet``), ``[S, B, ...] -> [S, K, B, A]``; ``prior`` is None or frozen.
    """

    def __init__(self, net: nn.Module, prior: nn.Module | None = None, prior_scale: float = 0.0):
        self.net = net
        self.prior = prior.requires_grad_(False) if prior is not None else None
        self.prior_scale = float(prior_scale)
        self.members = net.shape[1]

    def parameters(self) -> list[Tensor]:
        return self.net.layers()

    def prior_values(self, obs: Tensor) -> Tensor | None:
        """``beta p_k(obs)`` (no gradient), or None without a prior."""
        if self.prior is None:
            return None
        with torch.no_grad():
            return self.prior_scale * self.prior(obs)

    def values(self, obs: Tensor) -> Tensor:
        values = self.net(obs)
        prior = self.prior_values(obs)
        return values if prior is None else values + prior

    def target_copy(self) -> Ensemble:
        """A detached copy of the members (the prior module is shared, not copied)."""
        net = copy.deepcopy(self.net).requires_grad_(False)
        return Ensemble(net, self.prior, self.prior_scale)

    @torch.no_grad()
    def copy_from(self, online: Ensemble, tau: float = 1.0) -> None:
        """``theta <- tau theta_online + (1 - tau) theta`` for every member (tau = 1: a hard copy)."""
        for mine, theirs in zip(self.net.layers(), online.net.layers(), strict=True):
            if tau == 1.0:
                mine.copy_(theirs)
            else:
                mine.lerp_(theirs, tau)

    def state_dict(self) -> dict[str, Any]:
        return {"net": self.net.state_dict(), "prior": None if self.prior is None else self.prior.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["net"])
        if self.prior is not None:
            self.prior.load_state_dict(state["prior"])


class DiagonalLaplace:
    """A diagonal Laplace posterior over a seed-stacked critic's parameters (appendix Alg. 3).

    The candidate critics are ``theta + z_k / sqrt(F / m)`` with ``z_k ~ N(0, I)`` drawn once at
    initialisation and kept (the notebook does not resample them). After every optimiser step
    ``F <- (1 - alpha) F + [1 / Lambda_p^2 + n mean_i g_i^2 / sigma^2]`` and
    ``m <- (1 - alpha) m + 1``, where ``g_i`` is the gradient of the value output of sample ``i``,
    ``n`` the number of samples seen before this step, and ``Lambda_p = Lambda / sqrt(fan_in)``.
    """

    def __init__(self, critic: StackedMLP, generators: Sequence[torch.Generator], *, candidates: int,
                 prior_scale: float, fisher_lr: float, target_sigma: float, adaptive_sigma: bool):
        S, M, D, H, O = critic.shape
        K = self.candidates = candidates
        self.fisher_lr, self.target_sigma, self.adaptive_sigma = fisher_lr, target_sigma, adaptive_sigma
        self.num_seeds = S
        fan_in = [D, 1, H, 1, H, 1]  # kernels: their input size; biases: 1 (the notebook's max(1, 0))
        self.prior_precision = [
            torch.full_like(p, fan / prior_scale**2)
            for p, fan in zip(critic.layers(), fan_in, strict=True)
        ]
        self.fisher = [prec.clone() for prec in self.prior_precision]
        self.count = 1.0
        # z_k for each seed from the seed's own generator: [S, K, *parameter shape per seed].
        self.noise = []
        for p in critic.layers():
            draws = torch.stack([torch.randn((K, *p.shape[1:]), generator=g) for g in generators])
            self.noise.append(draws.to(p.device))

    def candidate_layers(self, layers: Sequence[Tensor]) -> list[Tensor]:
        """The K candidates' parameters in ``StackedMLP`` layout with K members:
        ``w1 [S, D, K*H]``, ``b1 [S, 1, K*H]``, then ``[S*K, ...]``."""
        S, K = self.num_seeds, self.candidates
        candidates = []
        for i, (p, z, fisher) in enumerate(zip(layers, self.noise, self.fisher, strict=True)):
            std = (self.count / fisher).sqrt()  # 1 / sqrt(F / m)
            theta = p.reshape(S, 1, *p.shape[1:]) + z * std.reshape(S, 1, *p.shape[1:])  # [S, K, ...]
            if i < 2:  # first layer: members side by side along the output axis
                theta = theta.permute(0, 2, 1, 3).reshape(S, p.shape[1], -1)
            else:
                theta = theta.reshape(S * K, *p.shape[1:])
            candidates.append(theta)
        return candidates

    @torch.no_grad()
    def update(self, critic: StackedMLP, obs: Tensor, samples_seen: int) -> None:
        """One Fisher EMA step on a minibatch ``obs`` [S, B, D] at the critic's current parameters.

        The per-sample squared gradients of a linear layer ``z = a W + b`` are
        ``g_i(W)^2 = (a_i^2)^T (dz_i^2)``, so ``mean_i g_i^2`` is one matmul of squares per layer;
        ``dz_i`` (the gradient of ``V(s_i)`` at the pre-activation) comes from one backward pass,
        since sample ``i``'s value depends on sample ``i`` alone.
        """
        w1, b1, w2, b2, w3, b3 = critic.layers()
        act = ACTIVATIONS[critic.activation]
        with torch.enable_grad():
            z1 = torch.baddbmm(b1, obs, w1).detach().requires_grad_()
            a1 = act(z1)
            z2 = torch.baddbmm(b2, a1, w2)
            a2 = act(z2)
            values = torch.baddbmm(b3, a2, w3)  # [S, B, 1]
            dz1, dz2 = torch.autograd.grad(values.sum(), [z1, z2])
        B = obs.shape[1]
        dz3 = torch.ones_like(values)
        squares = [
            torch.bmm(obs.square().transpose(1, 2), dz1.square()) / B, dz1.square().mean(1, keepdim=True),
            torch.bmm(a1.detach().square().transpose(1, 2), dz2.square()) / B, dz2.square().mean(1, keepdim=True),
            torch.bmm(a2.detach().square().transpose(1, 2), dz3) / B, dz3.mean(1, keepdim=True),
        ]
        mean_square_value = values.detach().square().mean(dim=(1, 2))  # [S]
        sigma = (self.target_sigma * mean_square_value if self.adaptive_sigma
                 else torch.full_like(mean_square_value, self.target_sigma))
        for i, (fisher, prior, g2) in enumerate(zip(self.fisher, self.prior_precision, squares, strict=True)):
            sigma2 = sigma.square().view(-1, *([1] * (g2.dim() - 1)))
            self.fisher[i] = (1 - self.fisher_lr) * fisher + (prior + samples_seen * g2 / sigma2)
        self.count = (1 - self.fisher_lr) * self.count + 1.0

    def state_dict(self) -> dict[str, Any]:
        return {"fisher": self.fisher, "count": self.count, "noise": self.noise}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        device = self.fisher[0].device
        self.fisher = [f.to(device) for f in state["fisher"]]
        self.noise = [z.to(device) for z in state["noise"]]
        self.count = float(state["count"])

