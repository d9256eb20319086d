"""Optimisers of the original code that torch does not have.

:class:`ObjaxAdam` is ``objax.optimizer.Adam`` (objax 1.x, the optimiser of every objax experiment of
the RPP paper's code: the synthetic ones, UCI, the transition models). It is not torch's Adam with
other defaults: objax adds ``eps`` *inside* the square root, ``p -= lr_t * m / sqrt(v + eps)`` with
``lr_t = lr * sqrt(1 - beta2^t) / (1 - beta1^t)``, where torch (and the Adam paper) divide by
``sqrt(v_hat) + eps``. With objax's default ``eps = 1e-8`` a parameter whose gradient is below
about ``1e-4`` (``sqrt(eps)``; early on ``1e-4 / sqrt(1 - beta2^t)``) moves by roughly
``lr_t * m / 1e-4`` instead of ``lr``: plain gradient descent at a fixed rate, much slower than Adam
once the loss and its gradients are small.
"""
from __future__ import annotations

import math
from typing import Iterable

import torch

__all__ = ["ObjaxAdam"]


class ObjaxAdam(torch.optim.Optimizer):
    """Adam as ``objax.optimizer.Adam`` computes it (``eps`` inside the square root).

    Args:
        params: parameters or parameter groups, as for :class:`torch.optim.Adam`.
        lr: learning rate.
        betas: ``(beta1, beta2)``.
        eps: added to the second moment before its square root (objax's default, 1e-8).

    Examples::

        >>> w = torch.nn.Parameter(torch.ones(3))
        >>> opt = ObjaxAdam([w], lr=0.1)
        >>> (w ** 2).sum().backward(); opt.step()
        >>> w.detach()
        tensor([0.9000, 0.9000, 0.9000])
    """

    def __init__(self, params: Iterable, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        if lr < 0 or eps < 0 or not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f"invalid ObjaxAdam settings lr={lr}, betas={betas}, eps={eps}")
        super().__init__(params, {"lr": lr, "betas": tuple(betas), "eps": eps})

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["step"] = torch.zeros((), dtype=torch.float64)
                    state["exp_avg"] = torch.zeros_like(p)
                    state["exp_avg_sq"] = torch.zeros_like(p)
                state["step"] += 1
                t = float(state["step"])
                g, m, v = p.grad, state["exp_avg"], state["exp_avg_sq"]
                m.lerp_(g, 1 - beta1)      # m += (1 - beta1) (g - m)
                v.lerp_(g * g, 1 - beta2)  # v += (1 - beta2) (g^2 - v)
                lr_t = group["lr"] * math.sqrt(1 - beta2 ** t) / (1 - beta1 ** t)
                p.addcdiv_(m, (v + group["eps"]).sqrt_(), value=-lr_t)
        return loss
