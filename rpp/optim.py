"""Optimisers of the original code that torch does not have.

:class:`ObjaxAdam` is ``objax.optimizer.Adam`` (objax 1.x, the optimiser of every objax experiment of
the RPP paper's code: the synthetic ones, UCI, the transition models). It is not torch's Adam with
other defaults: objax adds ``eps`` *inside* the square root, ``p -= lr_t * m / sqrt(v + eps)`` with
``lr_t = lr * sqrt(1 - beta2^t) / (1 - beta1^t)``, where torch (and the Adam paper) divide by
``sqrt(v_hat) + eps``. With objax's default ``eps = 1e-8`` a parameter whose gradient is below
about ``1e-4`` (``sqrt(eps)``; early on ``1e-4 / sqrt(1 - beta2^t)``) moves by roughly
``lr_t * m / 1e-4`` instead of ``lr``: plain gradient descent at a fixed rate, much slower than Adam
once the loss and its gradients are small.

:class:`ProjectedAdam` is Adam as the original code applies it to emlp's equivariant linear layers:
there the parameter is a full matrix ``w`` used through its projection ``W = P w``, so Adam's moments
are those of the dense entries, where ours (:class:`~rpp.nn.EquivariantLinear`) are of the coefficients
``c`` in an orthonormal basis ``Q`` (``W = Q c``). The two are not the same optimiser: for an orbit of
``k`` tied entries, Adam on ``c`` moves each entry by about ``lr / sqrt(k)``, Adam on ``w`` by ``lr``.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import torch

__all__ = ["ObjaxAdam", "ProjectedAdam", "projected_bases"]


def projected_bases(module: torch.nn.Module) -> dict[torch.Tensor, Any]:
    """The coefficient parameters of every :class:`~rpp.nn.EquivariantLinear` (and RPP linear) in
    ``module``, each mapped to the :class:`~rpp.nn.HomBasis` it spans: the parameters the original code
    held as full projected matrices (its bilinear layers' weights are coefficients there too)."""
    from .nn.linear import EquivariantLinear  # rpp.nn does not import this module

    bases: dict[torch.Tensor, Any] = {}
    for m in module.modules():
        if isinstance(m, EquivariantLinear):
            if m.weight_coeff.numel():
                bases[m.weight_coeff] = m.weight_basis
            if m.bias_coeff is not None and m.bias_coeff.numel():
                bases[m.bias_coeff] = m.bias_basis
    return bases


class ProjectedAdam(torch.optim.Optimizer):
    r"""Adam whose moments for basis coefficients live in the dense weight space the basis spans.

    For a parameter ``c`` with basis ``Q`` (``W = Q c``), each step computes the dense gradient
    ``Q grad_c`` (the projected gradient ``P dL/dW``, what the original's full matrix ``w`` receives),
    runs Adam's moments and division on those dense entries, and moves ``c`` by ``Q^T`` of the dense
    step: ``W`` follows exactly the path Adam on ``w`` with ``W = P w`` takes. Other parameters get
    plain Adam. Exact where the original's loss did not decay ``w`` (its EMLPs, SAC's critics): a decay
    ``wd |w|^2`` there also acts on ``w``'s component outside the subspace, whose gradient ``2 wd w_perp``
    enters Adam's moments; this optimiser has no such component (a prior on ``c`` is ``wd |P w|^2``).

    Args:
        params: parameters or parameter groups, as for :class:`torch.optim.Adam`.
        bases: parameter -> :class:`~rpp.nn.HomBasis` (e.g. :func:`projected_bases`); others get plain Adam.
        lr: learning rate.
        betas: ``(beta1, beta2)``.
        eps: Adam's epsilon.
        objax: the update of :class:`ObjaxAdam` (``eps`` inside the square root) instead of torch's.

    Examples::

        >>> net = RPPEMLP(rep_in, rep_out, G, ch=64)                          # doctest: +SKIP
        >>> opt = ProjectedAdam(net.parameters(), bases=projected_bases(net), lr=3e-4)
    """

    def __init__(self, params: Iterable, bases: Mapping[torch.Tensor, Any], lr: float = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8, objax: bool = False) -> None:
        if lr < 0 or eps < 0 or not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f"invalid {type(self).__name__} settings lr={lr}, betas={betas}, eps={eps}")
        super().__init__(params, {"lr": lr, "betas": tuple(betas), "eps": eps})
        self.bases = dict(bases)
        self.objax = bool(objax)  # not a group entry: ObjaxAdam checkpoints from before load as they were

    @staticmethod
    def _transpose(basis: Any, p: torch.Tensor, dense: torch.Tensor) -> torch.Tensor:
        """``Q^T dense`` for ``W = Q c``: the vector-Jacobian product of the basis' own assembly."""
        with torch.enable_grad():
            c = torch.zeros_like(p, requires_grad=True)
            (out,) = torch.autograd.grad(basis.assemble(c), c, dense)
        return out

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            lr, eps = group["lr"], group["eps"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                basis = self.bases.get(p)
                g = p.grad if basis is None else basis.assemble(p.grad)
                state = self.state[p]
                if not state:
                    state["step"] = torch.zeros((), dtype=torch.float64)
                    state["exp_avg"] = torch.zeros_like(g)
                    state["exp_avg_sq"] = torch.zeros_like(g)
                state["step"] += 1
                t = float(state["step"])
                m, v = state["exp_avg"], state["exp_avg_sq"]
                m.lerp_(g, 1 - beta1)  # m += (1 - beta1) (g - m)
                if self.objax:  # v += (1 - beta2) (g^2 - v); p -= lr_t m / sqrt(v + eps)
                    v.lerp_(g * g, 1 - beta2)
                    denom = (v + eps).sqrt_()
                    value = -lr * math.sqrt(1 - beta2 ** t) / (1 - beta1 ** t)
                else:  # torch.optim.Adam's arithmetic
                    v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
                    denom = (v.sqrt() / math.sqrt(1 - beta2 ** t)).add_(eps)
                    value = -lr / (1 - beta1 ** t)
                if basis is None:
                    p.addcdiv_(m, denom, value=value)
                else:
                    p.add_(self._transpose(basis, p, torch.zeros_like(m).addcdiv_(m, denom, value=value)))
        return loss


class ObjaxAdam(ProjectedAdam):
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
        super().__init__(params, {}, lr=lr, betas=betas, eps=eps, objax=True)
