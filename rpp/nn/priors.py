"""Gaussian priors of residual pathway layers, and their weight-decay form.

An RPP layer has weights ``W = A + B``: ``A`` is equivariant, written as coefficients ``c`` in an
*orthonormal* basis of the equivariant subspace (so ``|c|^2 = |A|_F^2``), and ``B`` is a free
matrix. The priors are

    c ~ N(0, s_eq^2 I),        B ~ N(0, s_basic^2 I)

(the paper: ``s_eq^2 = 1e6``, ``s_basic^2 = 3`` for the MuJoCo transition models). Because the
basis is orthonormal, the prior on ``c`` is the isotropic Gaussian of variance ``s_eq^2`` on the
subspace itself -- the same prior the original code expressed through a full matrix ``w_equiv``
projected onto the subspace (the component of ``w_equiv`` outside the subspace does not change the
output, so under weight decay it decays to 0 and ``|w_equiv|^2 -> |A|^2``).

``prior_penalty()`` of a model is the negative log prior up to a constant:

    sum |c_W|^2 / (2 s_eq^2) + sum |c_b|^2 / (2 s_eq^2)          equivariant weights and biases
  + sum |B|^2 / (2 s_basic^2) + sum |b_basic|^2 / (2 s_basic^2)  free weights and biases
  + sum |g|^2 / (2 s_basic^2)                                     free gains of the nonlinearity

(``c_W``, ``c_b``: coefficients of every linear layer's equivariant weight and bias; ``B``,
``b_basic``: the free weight and bias of every RPP linear layer; ``g``: the per-channel gains of each
RPP gated nonlinearity's free swish path). The bilinear layers' coefficients are not included by
default (flat prior), as in the original objax/flax layers and its SAC (their ``w`` matches neither
suffix); the original windy-pendulum runner that produced the paper's table did penalise them, with
every non-``_basic`` parameter (docs/original-code/synthetic.md): ``EMLP(..., bilinear_prior_var=v)``
gives them a prior. ``prior_penalty(include_bias=False)`` drops
the two bias terms, which is exactly what the original objax code penalised (its ``w_equiv`` and
``w_basic`` variables); the original RPP-conv code penalised biases too (the default here). Without
the free-bias term a free bias in every layer is unregularised, and on small data sets it overfits
(RPP-EMLP on 200 inertia examples: test MSE ~1.4x EMLP's without, ~EMLP's with).

MAP training minimises ``sum_i loss_i + prior_penalty()``; with a per-example mean loss that is

    loss = mse + model.prior_penalty() / n_train

(i.e. a Gaussian likelihood of variance 1/2 per averaged output, the scale convention of the
original code; multiply the mse by ``1 / (2 sigma^2)`` for another noise level).
The original code wrote the same objective as ``mse + equiv_wd*|A|^2 + basic_wd*|B|^2``, so

    equiv_wd = 1 / (2 n_train s_eq^2),      basic_wd = 1 / (2 n_train s_basic^2)

:func:`wd_from_prior_var` and :func:`prior_var_from_wd` convert between the two forms.
"""

from __future__ import annotations

from typing import Iterable

import torch
from torch import nn

__all__ = [
    "DEFAULT_EQUIV_PRIOR_VAR",
    "DEFAULT_BASIC_PRIOR_VAR",
    "RPP_INIT_SCALE",
    "wd_from_prior_var",
    "prior_var_from_wd",
    "gaussian_penalty",
    "grouped_penalty",
    "PriorLayer",
    "prior_penalty",
]

DEFAULT_EQUIV_PRIOR_VAR = 1e6
DEFAULT_BASIC_PRIOR_VAR = 3.0
RPP_INIT_SCALE = 1e-3
"""Free paths start at this multiple of a standard initialisation (as the original ``RPP_SCALE``)."""


def wd_from_prior_var(prior_var: float, n_train: int) -> float:
    """Weight-decay coefficient ``wd`` with ``wd*|w|^2 == |w|^2/(2 var)/n_train``.

    Examples::

        >>> wd_from_prior_var(3.0, 1000)   # basic_wd for s_basic^2 = 3 and 1000 examples
        0.00016666666666666666
    """
    if prior_var <= 0 or n_train <= 0:
        raise ValueError("prior_var and n_train must be positive")
    return 1.0 / (2.0 * n_train * prior_var)


def prior_var_from_wd(wd: float, n_train: int) -> float:
    """Prior variance equivalent to weight decay ``wd`` (``mse + wd*|w|^2``) at ``n_train`` examples."""
    if wd <= 0 or n_train <= 0:
        raise ValueError("wd and n_train must be positive")
    return 1.0 / (2.0 * n_train * wd)


def gaussian_penalty(tensors: Iterable[torch.Tensor], prior_var: float | None) -> torch.Tensor | float:
    """``sum |t|^2 / (2 prior_var)`` over ``tensors``; 0 for a flat prior (``prior_var=None``)."""
    if prior_var is None:
        return 0.0
    ts = list(tensors)
    if len(ts) > 1 and all(t.dtype == ts[0].dtype and t.device == ts[0].device for t in ts):
        # one product for all of them: two autograd nodes instead of two per tensor (a network's
        # prior is ~20 tensors, evaluated at every training step)
        flat = torch.cat([t.reshape(-1) for t in ts])
        return torch.dot(flat, flat) / (2.0 * prior_var)
    total: torch.Tensor | float = 0.0
    for t in ts:
        flat = t.reshape(-1)
        total = total + torch.dot(flat, flat)  # one pass, no temporary
    return total / (2.0 * prior_var)


PriorGroups = list[tuple[float | None, list[torch.Tensor]]]


def grouped_penalty(groups: PriorGroups) -> torch.Tensor | float:
    """``sum |t|^2 / (2 var)`` over ``(var, tensors)`` groups, one :func:`gaussian_penalty` per variance."""
    by_var: dict[float, list[torch.Tensor]] = {}
    for var, ts in groups:
        if var is not None:
            by_var.setdefault(var, []).extend(ts)
    total: torch.Tensor | float = 0.0
    for var, ts in by_var.items():
        total = total + gaussian_penalty(ts, var)
    return total


class PriorLayer:
    """Mixin for a layer whose own parameters carry Gaussian priors, given as ``own_prior_groups``:
    it adds ``own_prior_penalty`` (and ``_prior_penalty``, that method's name before rpp 0.2)."""

    def own_prior_groups(self, include_bias: bool = True) -> PriorGroups:  # pragma: no cover - abstract
        raise NotImplementedError

    def own_prior_penalty(self, include_bias: bool = True) -> torch.Tensor | float:
        """This module's own share of :func:`prior_penalty` (not its children's)."""
        return grouped_penalty(self.own_prior_groups(include_bias))

    def _prior_penalty(self, include_bias: bool = True) -> torch.Tensor | float:
        """The name of :meth:`own_prior_penalty` before rpp 0.2 (kept for code written against it)."""
        return self.own_prior_penalty(include_bias)


def prior_penalty(model: nn.Module, include_bias: bool = True) -> torch.Tensor | float:
    """Sum of ``own_prior_penalty(include_bias)`` over the submodules of ``model`` that define one.

    The protocol: a layer with a prior defines ``own_prior_penalty(include_bias=True)``, the negative
    log prior of its own parameters (not its children's; see the module docstring for what rpp's
    layers include), and any model built of such layers gets the sum. A submodule is counted once
    even when it is reachable twice. (``_prior_penalty``, the name before rpp 0.2, is still read.)
    Both are methods, looked up on the layer's class. rpp's layers also define
    ``own_prior_groups(include_bias=True)``, their tensors as ``(prior variance, tensors)`` groups:
    those are summed with one product per variance for the whole model.
    """
    groups: PriorGroups = []
    total: torch.Tensor | float = 0.0
    for m in model.modules():
        # looked up on the class: a Module's own __getattr__ makes every miss cost an exception
        cls = type(m)
        own_groups = getattr(cls, "own_prior_groups", None)
        if own_groups is not None:
            groups += own_groups(m, include_bias=include_bias)
            continue
        own = getattr(cls, "own_prior_penalty", None) or getattr(cls, "_prior_penalty", None)
        if own is not None:
            total = total + own(m, include_bias=include_bias)
    return grouped_penalty(groups) + total if groups else total
