"""A Gaussian over the last layer of a Q-network: ``Q(s, a) = w_a^T phi_theta(s)``, ``w_a ~ N(mu_a, Sigma_a)``.

The torso ``phi_theta`` is a one-member stacked network (``StackedMLP`` or ``StackedConvNet``)
whose own output layer is left unused: the features are its last hidden layer (after the
activation). The head is per action, per seed, and is refit by exact Bayesian linear regression
(``blr_posterior``), so it is held in float64 (mean, covariance and the covariance's Cholesky
factor for sampling). BDQN (Azizzadenesheli et al. 2018) is the agent over it.

Shapes: S seeds, A actions, d features, n transitions.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from torch import Tensor, nn

from ebo_bench.deep.nets import ACTIVATIONS, StackedConvNet, StackedMLP, binary_first_layer


def torso_features(net: nn.Module, x: Tensor) -> Tensor:
    """The last hidden layer of a one-member stacked network: ``[S, B, ...] -> [S, B, d]``.

    ``StackedMLP``: ``act(act(x W1 + b1) W2 + b2)`` (d = hidden); ``StackedConvNet``:
    ``relu(relu(conv(x)) W1 + b1)`` (d = its hidden FC width, 128 for MinAtar)."""
    if net.shape[1] != 1:
        raise ValueError(f"torso_features needs a one-member network, this one has {net.shape[1]}")
    if isinstance(net, StackedMLP):
        act = ACTIVATIONS[net.activation]
        D, H = net.shape[2], net.shape[3]
        if net.binary_input and D > H:
            h = act(binary_first_layer(x, net.w1, net.b1))
        else:
            h = act(torch.baddbmm(net.b1, x, net.w1))
        return act(torch.baddbmm(net.b2, h, net.w2))
    if isinstance(net, StackedConvNet):
        S, B = x.shape[:2]
        image = x.float().permute(1, 0, 4, 2, 3).reshape(B, -1, *x.shape[2:4])  # [B, S*C, H, W]
        h = torch.relu(nn.functional.conv2d(image, net.conv_w, net.conv_b, groups=S))
        h = h.reshape(B, S, -1).transpose(0, 1)  # [S, B, flat]
        return torch.relu(torch.baddbmm(net.b1, h, net.w1))
    raise TypeError(f"torso_features supports StackedMLP and StackedConvNet, got {type(net).__name__}")


def torso_layers(net: nn.Module) -> list[Tensor]:
    """The torso's parameters (every layer but the unused output layer)."""
    return net.layers()[:4]


def blr_statistics(features: Tensor, actions: Tensor, targets: Tensor, num_actions: int) -> tuple[Tensor, Tensor]:
    """Per-action sufficient statistics ``P_a = sum_{i: a_i = a} phi_i phi_i^T`` ``[S, A, d, d]`` and
    ``u_a = sum_{i: a_i = a} phi_i y_i`` ``[S, A, d]`` of ``features`` [S, n, d], ``actions`` [S, n],
    ``targets`` [S, n] (one pass: an einsum over the one-hot actions, spec 2.9)."""
    onehot = nn.functional.one_hot(actions, num_actions).to(features.dtype)  # [S, n, A]
    precision = torch.einsum("snd,sne,sna->sade", features, features, onehot)
    moment = torch.einsum("snd,sn,sna->sad", features, targets, onehot)
    return precision, moment


def blr_posterior(features: Tensor, actions: Tensor, targets: Tensor, num_actions: int, prior_var: float,
                  noise_var: float, kappa: float) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The conjugate posterior of ``y_i = w_{a_i}^T phi_i + eps``, ``eps ~ N(0, noise_var)``,
    ``w_a ~ N(0, prior_var I)``, per seed and action, in float64:

        A_a = P_a / noise_var + I / prior_var,   mu_a = A_a^{-1} u_a / noise_var,   Sigma_a = kappa A_a^{-1}

    (kappa = 1: the exact posterior; BDQN's code shrinks it with kappa = prior_var). Returns
    ``mean`` [S, A, d], ``cov`` [S, A, d, d] (symmetrised), its Cholesky factor ``factor`` and
    ``ok`` [S, A]: False where ``A_a`` or ``Sigma_a`` could not be factorised (non-finite
    features or targets, or rounding), where the other outputs are not to be used.
    """
    phi, y = features.to(torch.float64), targets.to(torch.float64)
    # A non-finite transition fails its own action only: zeroed here (the one-hot einsum would
    # spread inf * 0 = NaN to every action), and that action keeps its old posterior.
    bad = ~(torch.isfinite(phi).all(-1) & torch.isfinite(y))  # [S, n]
    spoiled = (nn.functional.one_hot(actions, num_actions).bool() & bad[..., None]).any(1)  # [S, A]
    phi, y = phi.masked_fill(bad[..., None], 0.0), y.masked_fill(bad, 0.0)
    precision, moment = blr_statistics(phi, actions, y, num_actions)
    d = phi.shape[-1]
    eye = torch.eye(d, dtype=torch.float64, device=phi.device)
    A = precision / noise_var + eye / prior_var
    finite = ~spoiled & torch.isfinite(A).all(-1).all(-1) & torch.isfinite(moment).all(-1)
    # Factorise only finite matrices (the identity elsewhere): LAPACK on NaN is undefined, not an error.
    A = torch.where(finite[..., None, None], A, eye)
    chol_A, info_A = torch.linalg.cholesky_ex(A)
    mean = torch.cholesky_solve((moment / noise_var).unsqueeze(-1), chol_A).squeeze(-1)
    cov = kappa * torch.cholesky_inverse(chol_A)
    cov = (cov + cov.transpose(-1, -2)) / 2  # symmetrised before its own factorisation, as the BDQN port
    factor, info_cov = torch.linalg.cholesky_ex(cov)
    ok = finite & (info_A == 0) & (info_cov == 0)
    ok &= torch.isfinite(mean).all(-1) & torch.isfinite(factor).all(-1).all(-1)
    return mean, cov, factor, ok


class LastLayerGaussian:
    """A torso network and a per-action Gaussian head over its features, S seeds.

    ``values(obs)`` are those of the posterior-mean head ``[S, 1, B, A]``; ``sample_values`` those of
    explicit heads. The head starts at the prior ``N(0, prior_var I)`` (times ``kappa``, as every
    posterior covariance) and changes only at ``set_posterior``.
    """

    def __init__(self, torso: nn.Module, num_actions: int, prior_var: float, kappa: float):
        self.net = torso
        S = torso.shape[0]
        d = self.feature_size
        self.num_actions = int(num_actions)
        eye = torch.eye(d, dtype=torch.float64, device=torso.w1.device)
        self.mean = torch.zeros(S, num_actions, d, dtype=torch.float64, device=eye.device)
        self.cov = (kappa * prior_var * eye).expand(S, num_actions, d, d).clone()
        self.factor = torch.linalg.cholesky(self.cov)

    @property
    def feature_size(self) -> int:
        return int(self.net.shape[3])  # the MLP's hidden width, the conv net's FC width

    def parameters(self) -> list[Tensor]:
        return torso_layers(self.net)

    def features(self, obs: Tensor) -> Tensor:
        return torso_features(self.net, obs)

    def head_values(self, features: Tensor, heads: Tensor) -> Tensor:
        """``w^T phi``: ``features`` [S, B, d], ``heads`` [S, A, d] (one head) or [S, K, A, d] ->
        [S, B, A] or [S, K, B, A]."""
        heads = heads.to(features.dtype)
        if heads.dim() == 3:
            return torch.einsum("sbd,sad->sba", features, heads)
        return torch.einsum("sbd,skad->skba", features, heads)

    def values(self, obs: Tensor) -> Tensor:
        return self.head_values(self.features(obs), self.mean)[:, None]

    def sample_heads(self, noise: Tensor) -> Tensor:
        """Heads ``mu + L z`` for standard normals ``noise`` [S, ..., A, d] (float64)."""
        extra = noise.dim() - 3
        mean = self.mean.view(self.mean.shape[0], *([1] * extra), *self.mean.shape[1:])
        factor = self.factor.view(self.factor.shape[0], *([1] * extra), *self.factor.shape[1:])
        return mean + (factor @ noise.to(torch.float64).unsqueeze(-1)).squeeze(-1)

    @torch.no_grad()
    def set_posterior(self, mean: Tensor, cov: Tensor, factor: Tensor, ok: Tensor) -> Tensor:
        """Take the refit's posterior where ``ok`` [S, A]; elsewhere keep the old one (mean,
        covariance and factor together, so a sample is always from one refit's posterior).
        Returns the failures per seed [S]."""
        keep = ~ok
        self.mean = torch.where(keep[..., None], self.mean, mean)
        self.cov = torch.where(keep[..., None, None], self.cov, cov)
        self.factor = torch.where(keep[..., None, None], self.factor, factor)
        return keep.sum(1)

    def target_copy(self) -> LastLayerGaussian:
        target = copy.copy(self)
        target.net = copy.deepcopy(self.net).requires_grad_(False)
        target.mean, target.cov, target.factor = self.mean.clone(), self.cov.clone(), self.factor.clone()
        return target

    @torch.no_grad()
    def copy_from(self, online: LastLayerGaussian, tau: float = 1.0) -> None:
        """``p_target <- p_main``: the torso (Polyak with ``tau`` < 1) and the head's posterior."""
        for mine, theirs in zip(self.net.layers(), online.net.layers(), strict=True):
            mine.copy_(theirs) if tau == 1.0 else mine.lerp_(theirs, tau)
        self.mean, self.cov, self.factor = online.mean.clone(), online.cov.clone(), online.factor.clone()

    def state_dict(self) -> dict[str, Any]:
        return {"net": self.net.state_dict(), "mean": self.mean, "cov": self.cov, "factor": self.factor}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["net"])
        device = self.mean.device
        self.mean, self.cov, self.factor = (state[k].to(device) for k in ("mean", "cov", "factor"))
