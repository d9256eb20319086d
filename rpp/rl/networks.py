"""SAC's networks: tanh-Gaussian actors and twin Q critics, as MLPs (the baseline) or RPP-EMLPs.

As the original code (RL/jax_rl/networks/: policies.py, critic_net.py, rpp_emlp_parts.py):
- MLP: orthogonal(sqrt 2) weights, zero biases, ReLU; the actor's mean and std heads start 100x smaller.
- RPP: two ``MixedEMLPBlock``s of the env's ``middle_rep`` (256 wide) then a mixed linear head (this is
  :class:`rpp.nn.RPPEMLP` with ``num_layers=2``); the actor's head maps to ``action_rep + action_std_rep``
  (two heads in one linear map) and starts 100x smaller, free path included.
- std = clip(softplus(raw), e^-10, e^2) (the code's parameterisation, not exp of a clamped log-std).
- RPP networks see ``sym.features(obs)`` and act in the rep's action layout (mapped back to the env's
  order); MLP networks see the raw observation.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import torch
import torch.nn.functional as F
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -10.0, 2.0
SMALL_INIT = 0.01


def std_from_raw(raw: torch.Tensor) -> torch.Tensor:
    return F.softplus(raw).clamp(math.exp(LOG_STD_MIN), math.exp(LOG_STD_MAX))


def tanh_gaussian_sample(mean: torch.Tensor, std: torch.Tensor, generator: torch.Generator | None = None):
    """``tanh(mean + std * eps)``: the action of :func:`tanh_gaussian` (same draw), without its log-probability."""
    eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    return torch.tanh(mean + std * eps)


def tanh_gaussian(mean: torch.Tensor, std: torch.Tensor, generator: torch.Generator | None = None):
    """A reparameterised sample ``tanh(mean + std * eps)`` and its log-probability (summed over actions)."""
    eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    u = mean + std * eps
    # N(u; mean, std) minus log|d tanh(u)/du| in the stable form 2 (log 2 - u - softplus(-2u))
    logp = (-0.5 * eps.pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
    logp = logp - (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
    return torch.tanh(u), logp


class EnsembleLinear(nn.Module):
    """``k`` independent linear layers applied as one batched matmul: ``(k, B, in) -> (k, B, out)``."""

    def __init__(self, k: int, in_features: int, out_features: int, gain: float = math.sqrt(2)) -> None:
        super().__init__()
        self.k, self.in_features, self.out_features, self.gain = k, in_features, out_features, gain
        self.weight = nn.Parameter(torch.empty(k, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(k, 1, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            for w in self.weight:
                nn.init.orthogonal_(w.T, gain=self.gain)
            self.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"k={self.k}, in_features={self.in_features}, out_features={self.out_features}"


def _orthogonal(layer: nn.Linear, gain: float = math.sqrt(2)) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


class MLPActor(nn.Module):
    """Tanh-Gaussian policy: ReLU MLP body, linear mean and std heads (started 100x smaller).

    Shape:
        - Input: ``(B, obs_dim)``
        - Output: ``mean, std``, each ``(B, action_dim)`` (pre-tanh)
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256),
                 small_init: bool = True) -> None:
        super().__init__()
        dims = [obs_dim, *hidden]
        self.body = nn.Sequential(*[m for a, b in zip(dims, dims[1:]) for m in (_orthogonal(nn.Linear(a, b)), nn.ReLU())])
        self.head = _orthogonal(nn.Linear(dims[-1], 2 * action_dim), gain=math.sqrt(2) * (SMALL_INIT if small_init else 1))
        self.action_dim = action_dim

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, raw = self.head(self.body(obs)).split(self.action_dim, dim=-1)
        return mean, std_from_raw(raw)

    def prior_penalty(self) -> torch.Tensor | float:
        return 0.0  # the original's weight decay matches no MLP parameter


class MLPTwinQ(nn.Module):
    """Two independent ReLU Q networks on ``[obs, action]``, evaluated together as batched matmuls.

    Shape:
        - Input: ``obs (B, obs_dim)``, ``action (B, action_dim)``
        - Output: ``(2, B)``
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        dims = [obs_dim + action_dim, *hidden, 1]
        self.layers = nn.ModuleList(EnsembleLinear(2, a, b) for a, b in zip(dims, dims[1:]))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = torch.cat([obs, action], -1).expand(2, -1, -1)
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i < len(self.layers) - 1:
                h = F.relu(h)
        return h.squeeze(-1)

    def prior_penalty(self) -> torch.Tensor | float:
        return 0.0


class RPPActor(nn.Module):
    """Tanh-Gaussian policy whose network is an RPP-EMLP from the env's state rep to its action reps.

    Args:
        sym: an :func:`rpp.rl.symmetries.get` object (group, reps, features, action layout).
        equiv_prior_var, basic_prior_var: the priors of the equivariant and free paths (the penalty is
            added to the actor loss unscaled: the original's ``wd * |w|^2`` has ``var = 1 / (2 wd)``).
        num_layers: hidden RPP-EMLP blocks (the original: 2, one per ``hidden_dims`` entry).
    """

    def __init__(self, sym: Any, equiv_prior_var: float | None = None, basic_prior_var: float | None = None,
                 num_layers: int = 2, small_init: bool = True, bilinear_rank: int | None = 1) -> None:
        super().__init__()
        from rpp.nn import RPPEMLP

        self.sym = sym
        self.action_dim = sym.action_dim
        self.net = RPPEMLP(sym.state_rep, sym.action_rep + sym.action_std_rep, sym.group, ch=sym.middle_rep,
                           num_layers=num_layers, equiv_prior_var=equiv_prior_var, basic_prior_var=basic_prior_var,
                           bilinear_rank=bilinear_rank)
        if small_init:
            _scale_head(self.net, SMALL_INIT)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._heads(self.net(self.sym.features(obs)))

    def frozen_forward(self) -> Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """:meth:`forward` with this moment's weights bound in (:meth:`rpp.nn.EMLP.frozen_forward`): for
        the calls between two updates (acting, the next update's target), without gradients."""
        net = self.net.frozen_forward()
        return lambda obs: self._heads(net(self.sym.features(obs)))

    def _heads(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, raw = out.split(self.action_dim, dim=-1)
        return self.sym.actions_to_env(mean), std_from_raw(self.sym.actions_to_env(raw))

    def prior_penalty(self) -> torch.Tensor | float:
        return self.net.prior_penalty()


class RPPTwinQ(nn.Module):
    """Two independent RPP-EMLP Q networks from ``state_rep + action_rep`` to a scalar, evaluated
    together (:func:`rpp.nn.stacked.stacked_forward`: one batched op per layer for both).

    Shape:
        - Input: ``obs (B, obs_dim)``, ``action (B, action_dim)``
        - Output: ``(2, B)``
    """

    def __init__(self, sym: Any, equiv_prior_var: float | None = None, basic_prior_var: float | None = None,
                 num_layers: int = 2, bilinear_rank: int | None = 1) -> None:
        super().__init__()
        from rpp.nn import RPPEMLP
        from rpp.reps import Scalar

        self.sym = sym
        self.q = nn.ModuleList(RPPEMLP(sym.state_rep + sym.action_rep, Scalar, sym.group, ch=sym.middle_rep,
                                       num_layers=num_layers, equiv_prior_var=equiv_prior_var,
                                       basic_prior_var=basic_prior_var, bilinear_rank=bilinear_rank)
                               for _ in range(2))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        from rpp.nn import stacked_forward

        x = torch.cat([self.sym.features(obs), self.sym.actions_from_env(action)], -1)
        return stacked_forward(self.q, x).squeeze(-1)  # both networks' layers as batched ops

    def prior_penalty(self) -> torch.Tensor | float:
        return sum(q.prior_penalty() for q in self.q)


@torch.no_grad()
def _scale_head(net: nn.Module, scale: float) -> None:
    head = net.network[-1]
    for p in head.parameters():
        p.mul_(scale)


def free_fraction(module: nn.Module) -> float:
    """``|free| / (|equivariant| + |free|)`` of the RPP layers' weights (0 for an all-equivariant net)."""
    from rpp.nn import RPPLinear
    from rpp.nn.diagnostics import free_share

    eq = free = 0.0
    for m in module.modules():
        if isinstance(m, RPPLinear):
            eq += float(m.equivariant_weight().detach().norm())
            free += float(m.weight_basic.detach().norm())
    return free_share(free, eq)
