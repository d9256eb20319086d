"""SAC's networks: tanh-Gaussian actors and twin Q critics, as MLPs (the baseline) or RPP-EMLPs.

As the original code (RL/jax_rl/networks/: policies.py, critic_net.py, rpp_emlp_parts.py):
- MLP: orthogonal(sqrt 2) weights, zero biases, ReLU; the actor's mean and std heads start 100x smaller.
- RPP: two ``MixedEMLPBlock``s of the env's ``middle_rep`` (256 wide) then a mixed linear head (this is
  :class:`rpp.nn.RPPEMLP` with ``num_layers=2``); the actor's head maps to ``action_rep + action_std_rep``
  (two heads in one linear map) and starts 100x smaller, free path included.
- std = clip(softplus(raw), e^-10, e^2) (the code's parameterisation, not exp of a clamped log-std).
- ``init="original"`` starts the RPP networks' linear layers as ``rpp/flax.py``'s ``MixedLinear`` does
  (:func:`original_init_`); the default keeps :class:`rpp.nn.RPPLinear`'s own initialisation.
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
INITS = ("ours", "original")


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


def _lecun_normal_(t: torch.Tensor, fan_in: int, scale: float = 1.0) -> torch.Tensor:
    """flax's ``lecun_normal``: a normal truncated at two standard deviations, rescaled to variance
    ``scale^2 / fan_in``."""
    std = scale / math.sqrt(fan_in) / 0.87962566103423978  # the truncated normal's std is 0.8796 x its sigma
    return nn.init.trunc_normal_(t, std=std, a=-2 * std, b=2 * std)


@torch.no_grad()
def original_init_(net: nn.Module, head_fan: int | None = None) -> nn.Module:
    """Re-initialise the :class:`rpp.nn.RPPLinear` layers of ``net`` as the original's flax
    ``MixedLinear`` (``rpp/flax.py``, the version its RL code imports).

    There, with ``w`` stored as ``(out, in)``, flax's ``lecun_normal`` reads ``out`` as the fan-in:
    the equivariant weight is ``P w`` with ``w`` of variance ``1 / out``, the free weight ``1e-3`` times
    such a draw, the equivariant bias zero and the free bias ``1e-3`` times a draw of variance
    ``1 / out`` (its ``(out, 1)`` shape). The output layer of a critic (``out = 1``) thus starts with
    entries of variance 1 before projection, where :class:`rpp.nn.RPPLinear`'s orthogonal rows have
    norm 1. Bilinear layers and the gated nonlinearities' free weights are left as they are (the
    latter already start at ``1e-3`` as there).

    Args:
        net: a module holding RPP linear layers (e.g. :class:`rpp.nn.RPPEMLP`).
        head_fan: the fan-in of the last RPP linear layer, where it stands for several flax heads
            (the actor's mean and std heads are one layer here, two of ``|A|`` outputs there).
    """
    from rpp.nn import RPPLinear
    from rpp.nn.priors import RPP_INIT_SCALE

    layers = [m for m in net.modules() if isinstance(m, RPPLinear)]
    for i, m in enumerate(layers):
        fan = head_fan if head_fan is not None and i == len(layers) - 1 else m.out_features
        if m.weight_coeff.numel():
            m.weight_coeff.copy_(m.weight_basis.project_flat(_lecun_normal_(torch.empty_like(m.weight_basic), fan)))
        _lecun_normal_(m.weight_basic, fan, RPP_INIT_SCALE)
        if m.bias_coeff is not None:
            m.bias_coeff.zero_()
        if m.bias_basic is not None:
            _lecun_normal_(m.bias_basic, fan, RPP_INIT_SCALE)
    return net


class RPPActor(nn.Module):
    """Tanh-Gaussian policy whose network is an RPP-EMLP from the env's state rep to its action reps.

    Args:
        sym: an :func:`rpp.rl.symmetries.get` object (group, reps, features, action layout).
        equiv_prior_var, basic_prior_var: the priors of the equivariant and free paths (the penalty is
            added to the actor loss unscaled: the original's ``wd * |w|^2`` has ``var = 1 / (2 wd)``).
        num_layers: hidden RPP-EMLP blocks (the original: 2, one per ``hidden_dims`` entry).
        small_init: start the output layer 100x smaller (the original's default).
        init: ``ours`` (:class:`rpp.nn.RPPLinear`'s) or ``original`` (:func:`original_init_`).
        free_path: False for an exactly equivariant policy (an :class:`rpp.nn.EMLP`, the RPP-EMLP without
            its free path; ``basic_prior_var`` must then be None and ``init`` ``ours``).
    """

    def __init__(self, sym: Any, equiv_prior_var: float | None = None, basic_prior_var: float | None = None,
                 num_layers: int = 2, small_init: bool = True, bilinear_rank: int | None = 1,
                 init: str = "ours", free_path: bool = True) -> None:
        super().__init__()
        from rpp.nn import EMLP, RPPEMLP

        self.sym = sym
        self.action_dim = sym.action_dim
        reps = (sym.state_rep, sym.action_rep + sym.action_std_rep, sym.group)
        if free_path:
            self.net = RPPEMLP(*reps, ch=sym.middle_rep, num_layers=num_layers, equiv_prior_var=equiv_prior_var,
                               basic_prior_var=basic_prior_var, bilinear_rank=bilinear_rank)
        elif basic_prior_var is not None or _check_init(init) != "ours":
            raise ValueError("an actor without a free path takes no basic_prior_var and only init 'ours'")
        else:
            self.net = EMLP(*reps, ch=sym.middle_rep, num_layers=num_layers, equiv_prior_var=equiv_prior_var,
                            bilinear_rank=bilinear_rank)
        if _check_init(init) == "original":
            original_init_(self.net, head_fan=self.action_dim)  # two heads of |A| outputs there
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

    Args:
        sym, equiv_prior_var, basic_prior_var, num_layers, bilinear_rank, init: as :class:`RPPActor`
            (no smaller output layer: the original's critics start theirs at full scale).
        free_path: False for exactly invariant critics (two :class:`rpp.nn.EMLP` networks, the RPP-EMLPs
            without their free paths; ``basic_prior_var`` must then be None and ``init`` ``ours``).

    Shape:
        - Input: ``obs (B, obs_dim)``, ``action (B, action_dim)``
        - Output: ``(2, B)``
    """

    def __init__(self, sym: Any, equiv_prior_var: float | None = None, basic_prior_var: float | None = None,
                 num_layers: int = 2, bilinear_rank: int | None = 1, init: str = "ours",
                 free_path: bool = True) -> None:
        super().__init__()
        from rpp.nn import EMLP, RPPEMLP
        from rpp.reps import Scalar

        self.sym = sym
        if free_path:
            net, free = RPPEMLP, {"basic_prior_var": basic_prior_var}
        elif basic_prior_var is not None or _check_init(init) != "ours":
            raise ValueError("critics without a free path take no basic_prior_var and only init 'ours'")
        else:
            net, free = EMLP, {}
        self.q = nn.ModuleList(net(sym.state_rep + sym.action_rep, Scalar, sym.group, ch=sym.middle_rep,
                                   num_layers=num_layers, equiv_prior_var=equiv_prior_var,
                                   bilinear_rank=bilinear_rank, **free)
                               for _ in range(2))
        if _check_init(init) == "original":
            for q in self.q:
                original_init_(q)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        from rpp.nn import stacked_forward

        x = torch.cat([self.sym.features(obs), self.sym.actions_from_env(action)], -1)
        return stacked_forward(self.q, x).squeeze(-1)  # both networks' layers as batched ops

    def prior_penalty(self) -> torch.Tensor | float:
        return sum(q.prior_penalty() for q in self.q)


def _check_init(init: str) -> str:
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    return init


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


def rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    """``rms(a - b) / (rms(a) + rms(b))``, the original's ``rel_err`` (RL/jax_rl/evaluation.py)."""
    rms = lambda t: float(t.double().pow(2).mean().sqrt())  # noqa: E731
    den = rms(a) + rms(b)
    return rms(a - b) / den if den > 0 else 0.0


@torch.no_grad()
def policy_equivariance_error(actor: nn.Module, sym: Any, obs) -> float:
    """How far ``actor``'s mean action (before the tanh) is from equivariant on the raw observations
    ``obs`` (N, obs_dim): the mean over the group elements ``g`` of :meth:`sym.check_elements
    <rpp.rl.symmetries.EnvSymmetry.check_elements>` (every discrete generator; three rotations for a Lie
    group) of :func:`rel_err` between ``mean(T_g s)`` and ``A_g mean(s)``. 0 for an equivariant policy.
    The original logged the same quantity, with one random group element per state (for Z2 half of them
    the identity, which halves it), every eighth evaluation; NaN where the actor's input cannot be moved
    (an MLP on Humanoid's 270-entry observation, of which the reps cover 45)."""
    import numpy as np

    obs = np.asarray(obs, dtype=np.float64)
    p = next(actor.parameters())
    if isinstance(actor, MLPActor) and obs.shape[-1] != sym.obs_dim:
        return math.nan

    def mean(x):
        return actor(torch.as_tensor(x, dtype=p.dtype, device=p.device))[0].double().cpu()

    m0 = mean(obs)
    errs = [rel_err(mean(sym.transform_obs(obs, g)), torch.as_tensor(sym.transform_actions(m0.numpy(), g)))
            for _, g in sym.check_elements()]
    return float(np.mean(errs))


@torch.no_grad()
def critic_invariance_error(critic: nn.Module, sym: Any, obs, actions, centered: bool = False) -> float:
    """How far the twin critics' Q is from invariant at the raw observations ``obs`` (N, obs_dim) and
    env-order ``actions`` (N, action_dim): the mean over :meth:`sym.check_elements
    <rpp.rl.symmetries.EnvSymmetry.check_elements>` of :func:`rel_err` between ``Q(T_g s, A_g a)`` and
    ``Q(s, a)``, both networks' values together. 0 for invariant critics (an exact symmetry's optimal Q
    is invariant); NaN where the critics' input cannot be moved (MLPs on Humanoid's 270-entry
    observation). Q's common offset over the states dominates its rms, so this is small for any
    critic; ``centered`` measures the error against Q's spread over the states instead (each network's
    mean Q on ``obs`` subtracted from both sides)."""
    import numpy as np

    obs, actions = np.asarray(obs, dtype=np.float64), np.asarray(actions, dtype=np.float64)
    p = next(critic.parameters())
    if isinstance(critic, MLPTwinQ) and obs.shape[-1] != sym.obs_dim:
        return math.nan

    def q(x, a):
        return critic(*(torch.as_tensor(v, dtype=p.dtype, device=p.device) for v in (x, a))).double().cpu()

    q0 = q(obs, actions)
    mean = q0.mean(-1, keepdim=True) if centered else 0.0
    errs = [rel_err(q(sym.transform_obs(obs, g), sym.transform_actions(actions, g)) - mean, q0 - mean)
            for _, g in sym.check_elements()]
    return float(np.mean(errs))
