"""Soft actor-critic as the RPP paper ran it (original RL/jax_rl/agents/sac/, configs/sac_default.py).

One :meth:`SAC.update` is, in the original's order: the twin critics on the soft Bellman target
(next actions from the current actor, the target critics, the current temperature; loss = the sum of
the two MSEs), a Polyak step of the target critics, the actor on ``alpha * log pi - min Q`` (the new
critics), and the temperature on ``alpha * (entropy - target)`` (the original's alpha form, not the
log-alpha form). Each of the three optimisers clips its own gradient to global norm ``grad_clip``; the
priors' penalties are part of the losses, so they are clipped with them.

Examples:
    >>> agent = SAC(MLPActor(11, 3), MLPTwinQ(11, 3), action_dim=3)          # doctest: +SKIP
    >>> info = agent.update(buffer.sample(256, generator))                    # doctest: +SKIP
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Callable

import torch
from torch import nn

from ..optim import ProjectedAdam, projected_bases
from .networks import tanh_gaussian, tanh_gaussian_sample


@dataclass
class SACConfig:
    """The update's hyper-parameters (defaults: the original code's)."""

    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3e-4
    betas: tuple[float, float] = (0.9, 0.999)
    grad_clip: float | None = 0.5
    init_temperature: float = 1.0
    target_entropy: float | None = None  # None: -|A| / 2
    # "coefficients": Adam on the equivariant layers' basis coefficients; "dense": its moments on the
    # dense entries, as the original's Adam on the full matrices it projects (rpp.optim.ProjectedAdam)
    equiv_adam: str = "coefficients"


class _FusedStep:
    """``clip_grad_norm_(params, max_norm, foreach=True)`` then ``opt.step()`` for a fused CPU Adam over one
    parameter list, as the kernel calls torch's own code makes for them (so bit for bit the same) without
    its per-call Python: grouping by device and dtype, hooks, state lookups (~0.1-0.2 ms per optimiser
    and update here, a few per cent of an MLP SAC update). Anything else (another optimiser, CUDA, a
    missing gradient, state not yet created) goes through torch's calls."""

    def __init__(self, opt: torch.optim.Optimizer, params: list[torch.Tensor]) -> None:
        self.opt, self.params = opt, params
        group = opt.param_groups[0] if len(opt.param_groups) == 1 else {}
        self.fast = (type(opt) is torch.optim.Adam and group.get("fused") and len(group["params"]) == len(params)
                     and all(a is b for a, b in zip(group["params"], params))
                     and not (group["amsgrad"] or group["maximize"] or group["weight_decay"]
                              or group.get("decoupled_weight_decay") or group["differentiable"])
                     and all(p.device.type == "cpu" and p.dtype == params[0].dtype for p in params))
        self._state: tuple | None = None  # (opt.state it was read from, exp_avgs, exp_avg_sqs, steps)

    def __call__(self, max_norm: float | None) -> None:
        grads = [p.grad for p in self.params]
        # (the device again: a module's .to() moves its parameters in place, after this was built)
        fast = self.fast and self.params[0].is_cpu and all(g is not None for g in grads)
        state = self._state_lists() if fast else None
        if state is None:
            if max_norm is not None:
                nn.utils.clip_grad_norm_(self.params, max_norm, foreach=True)
            self.opt.step()
            return
        with torch.no_grad():
            if max_norm is not None:  # clip_grad_norm_'s own arithmetic
                total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)), 2.0)
                torch._foreach_mul_(grads, torch.clamp(max_norm / (total + 1e-6), max=1.0))
            group = self.opt.param_groups[0]
            exp_avgs, exp_avg_sqs, steps = state
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(self.params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False,
                               lr=group["lr"], beta1=group["betas"][0], beta2=group["betas"][1],
                               weight_decay=0.0, eps=group["eps"], maximize=False, grad_scale=None, found_inf=None)

    def _state_lists(self) -> tuple | None:
        st = self.opt.state  # a new dict after load_state_dict: read again then
        if self._state is None or self._state[0] is not st:
            if any(p not in st for p in self.params):
                return None  # the first step creates it
            self._state = (st, [st[p]["exp_avg"] for p in self.params], [st[p]["exp_avg_sq"] for p in self.params],
                           [st[p]["step"] for p in self.params])
        return self._state[1:]


def _adam(params, cfg: SACConfig, module: nn.Module | None = None) -> torch.optim.Optimizer:
    params = list(params)
    kw = {"lr": cfg.lr, "betas": cfg.betas, "eps": 1e-8}
    if cfg.equiv_adam not in ("coefficients", "dense"):
        raise ValueError(f"SACConfig.equiv_adam must be 'coefficients' or 'dense', not {cfg.equiv_adam!r}")
    bases = projected_bases(module) if module is not None and cfg.equiv_adam == "dense" else {}
    if bases:
        return ProjectedAdam(params, bases, **kw)
    if all(p.device.type == "cpu" for p in params):
        kw["fused"] = True  # one kernel per step for all parameters
    return torch.optim.Adam(params, **kw)


class SAC(nn.Module):
    """Actor, twin critics with target copies, learned temperature, and their optimisers.

    Args:
        actor: module ``obs -> (mean, std)`` of the pre-tanh Gaussian, with ``prior_penalty()``.
        critic: module ``(obs, action) -> (2, B)`` Q values, with ``prior_penalty()``.
        action_dim: for the default target entropy ``-action_dim / 2``.
        cfg: :class:`SACConfig`.
        generator: the random stream of the policy's samples (part of a checkpoint).
    """

    def __init__(self, actor: nn.Module, critic: nn.Module, action_dim: int, cfg: SACConfig | None = None,
                 generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.cfg = cfg or SACConfig()
        self.actor, self.critic = actor, critic
        self.critic_target = copy.deepcopy(critic).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(self.cfg.init_temperature)))
        self.target_entropy = (-action_dim / 2 if self.cfg.target_entropy is None else self.cfg.target_entropy)
        # parameter lists walked once: a module's parameters() traversal costs ~0.1 ms per call here
        self._actor_params = list(self.actor.parameters())
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        self.actor_opt = _adam(self._actor_params, self.cfg, self.actor)
        self.critic_opt = _adam(self._critic_params, self.cfg, self.critic)
        self.alpha_opt = _adam([self.log_alpha], self.cfg)
        # each optimiser's clip + step (bench/sac_update.py's +torchstep turns their fast paths off)
        self.actor_step = _FusedStep(self.actor_opt, self._actor_params)
        self.critic_step = _FusedStep(self.critic_opt, self._critic_params)
        self.alpha_step = _FusedStep(self.alpha_opt, [self.log_alpha])
        self.generator = generator
        self._policy: tuple[tuple, Callable] | None = None  # (the actor's parameter key, its frozen forward)

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    def policy(self) -> Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """The actor as a function of its current weights, for the calls between two actor steps (every
        env step's action, the next update's target): an actor with ``frozen_forward()`` (RPP) assembles
        its dense weights once per step instead of at every call. Call without gradients."""
        build = getattr(self.actor, "frozen_forward", None)
        if build is None:
            return self.actor
        # the fused optimiser step does not bump versions (update() drops the function itself); a
        # load_state_dict or .to() does, or makes new tensors
        key = tuple((p.data_ptr(), p._version) for p in self._actor_params)
        if self._policy is None or self._policy[0] != key:
            self._policy = (key, build())
        return self._policy[1]

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions in [-1, 1] for a batch of observations (``tanh(mean)`` when ``deterministic``)."""
        mean, std = self.policy()(obs)
        if deterministic:
            return torch.tanh(mean)
        return tanh_gaussian_sample(mean, std, self.generator)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One gradient step of critics, targets, actor and temperature on ``batch``; returns the losses
        (as 0-d tensors, so that reading them does not force a sync every step)."""
        cfg = self.cfg
        obs, action, reward, next_obs = batch["obs"], batch["action"], batch["reward"], batch["next_obs"]
        not_done = 1.0 - batch["terminated"]
        alpha = self.log_alpha.detach().exp()

        # critics: soft Bellman target from the current actor and the target critics
        with torch.no_grad():
            mean, std = self.policy()(next_obs)  # the actor's weights since its last step
            next_action, next_logp = tanh_gaussian(mean, std, self.generator)
            next_q = self.critic_target(next_obs, next_action).min(0).values
            target = reward + cfg.gamma * not_done * (next_q - alpha * next_logp)
        q = self.critic(obs, action)
        critic_loss = (q - target).pow(2).mean(1).sum() + self.critic.prior_penalty()
        self._step(self.critic_step, critic_loss)

        with torch.no_grad():  # Polyak averaging of the targets, every step
            torch._foreach_lerp_(self._target_params, self._critic_params, cfg.tau)

        # actor: the critics' weights are not trained here (no gradient is computed for them)
        for p in self._critic_params:
            p.requires_grad_(False)
        mean, std = self.actor(obs)
        new_action, logp = tanh_gaussian(mean, std, self.generator)
        q_pi = self.critic(obs, new_action).min(0).values
        actor_loss = (alpha * logp - q_pi).mean() + self.actor.prior_penalty()
        self._step(self.actor_step, actor_loss)
        self._policy = None
        for p in self._critic_params:
            p.requires_grad_(True)

        # temperature: alpha * (entropy - target), the entropy measured before the actor's step. Its
        # gradient in log alpha is the loss itself: set directly, clipped as clip_grad_norm_ would
        # (|g| is the norm of one scalar), without an autograd pass for one number
        entropy = -logp.detach().mean()
        with torch.no_grad():
            grad = self.log_alpha.exp() * (entropy - self.target_entropy)
            if cfg.grad_clip is not None:
                grad = grad * (cfg.grad_clip / (grad.abs() + 1e-6)).clamp(max=1.0)
        self.log_alpha.grad = grad
        self.alpha_step(None)
        return {"critic_loss": critic_loss.detach(), "actor_loss": actor_loss.detach(), "entropy": entropy,
                "q": q.detach().mean()}

    def _step(self, step: _FusedStep, loss: torch.Tensor) -> None:
        step.opt.zero_grad(set_to_none=True)
        loss.backward()
        step(self.cfg.grad_clip)

    def training_state(self) -> dict:
        """Everything an exact resume needs: networks, targets, temperature, optimisers, RNG stream."""
        return {"model": self.state_dict(), "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(), "alpha_opt": self.alpha_opt.state_dict(),
                "generator": self.generator.get_state() if self.generator is not None else None}

    def load_training_state(self, state: dict) -> None:
        self.load_state_dict(state["model"])
        self._policy = None
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        if self.generator is not None and state["generator"] is not None:
            self.generator.set_state(state["generator"])
