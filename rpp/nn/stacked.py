"""Several EMLPs of one architecture evaluated together, every layer one batched op for all of them.

SAC's twin critics are two RPP-EMLPs on the same input. Run one after the other, their update is
bound by the number of operator calls, not by arithmetic (at batch 256 on a CPU most of it does not
grow with the batch); evaluated together, each layer assembles the ``k`` weight matrices with one
gather and multiplies with one batched GEMM per block, so the calls are those of one network. The
parameters stay in their own modules (state dicts, optimisers and priors are unchanged); gradients
reach them through the stacking.

It pays only where the calls, not the arithmetic, bound the networks: ``python bench/stacked_forward.py``
(1 thread) measured SAC's Hopper critic (256 wide, batch 256) 1.12x faster forward + backward at k = 2 and
4 and 0.95x at k = 8, but inertia's ch-384 RPP-EMLP at batch 500 0.71-0.91x (its stacked activations,
megabytes each, are allocated from fresh pages every call).

Examples::

    >>> qs = [RPPEMLP(rep_in, Scalar, G, ch=64, num_layers=2) for _ in range(2)]   # doctest: +SKIP
    >>> stacked_forward(qs, x).shape                     # == torch.stack([q(x) for q in qs]).shape
    torch.Size([2, 256, 1])
"""

from __future__ import annotations

import weakref
from typing import Any, Sequence

import torch
from torch import nn

from . import kernels
from .bilinear import BiLinear
from .emlp import EMLP, EMLPBlock
from .gated import GatedNonlinearity, RPPGatedNonlinearity
from .linear import EquivariantLinear, RPPLinear, frozen_active

__all__ = ["stacked_forward"]

_CHECKED: dict[tuple[int, ...], list[weakref.ref]] = {}
_MISMATCH = "stacked_forward: the models differ in architecture (layers, reps, parameter shapes, dtype or device)"


def stacked_forward(models: Sequence[EMLP], x: torch.Tensor) -> torch.Tensor:
    """``torch.stack([m(x) for m in models])`` for :class:`~rpp.nn.EMLP` / :class:`~rpp.nn.RPPEMLP`
    networks of identical architecture, computed as one network of batched operations.

    Falls back to evaluating the models one by one where the batched form would not apply: inside
    :func:`~rpp.nn.frozen_weights` without gradients (the models' own frozen plans are faster), under
    ``torch.compile`` or for compiled models, and (per bilinear layer) where the fused CPU kernels are
    unavailable.

    Args:
        models: EMLPs with the same layers, representations and parameter shapes.
        x: the input all of them read, ``(*, rep_in.size())``.

    Shape:
        - Output: ``(len(models), *, rep_out.size())``
    """
    models = list(models)
    if not models:
        raise ValueError("stacked_forward needs at least one model")
    if (len(models) == 1 or torch.compiler.is_compiling() or (frozen_active() and not torch.is_grad_enabled())
            or any(getattr(m, "_compiled_call_impl", None) is not None for m in models)):
        # m(x), not EMLP.forward: a compiled model runs its compiled graph only through its __call__
        return torch.stack([m(x) if type(m).forward is EMLP.forward else EMLP.forward(m, x) for m in models])
    _check(models)
    lead = x.shape[:-1]
    h = x.reshape(-1, x.shape[-1]).t().unsqueeze(0).expand(len(models), -1, -1)
    for layers in zip(*(m.network for m in models)):
        if isinstance(layers[0], EMLPBlock):
            lin = _linear([b.linear for b in layers], h)
            h = _nonlinearity([b.nonlinearity for b in layers], lin + _bilinear([b.bilinear for b in layers], lin))
        else:
            h = _linear(layers, h)
    return h.transpose(1, 2).reshape(len(models), *lead, h.shape[1])


def _linear(layers: Sequence[EquivariantLinear], h: torch.Tensor) -> torch.Tensor:
    """``(k, in, B) -> (k, out, B)``: each layer's ``W x + b``."""
    first = layers[0]
    w = first.weight_basis.assemble_many(torch.stack([m.weight_coeff for m in layers]))
    if isinstance(first, RPPLinear):
        w = w + torch.stack([m.weight_basic for m in layers])
    if first.bias_basis is None:
        return torch.bmm(w, h)
    b = first.bias_basis.assemble_many(torch.stack([m.bias_coeff for m in layers]))
    if isinstance(first, RPPLinear):
        b = b + torch.stack([m.bias_basic for m in layers])
    return torch.baddbmm(b.unsqueeze(2), w, h)


def _bilinear(layers: Sequence[BiLinear], h: torch.Tensor) -> torch.Tensor:
    first = layers[0]
    if not first.paths:
        return h.new_zeros(h.shape[0], first.out_features, h.shape[2])
    if first._y_form is None or not kernels.available(h):
        return torch.stack([m.forward_t(hk) for m, hk in zip(layers, h)])
    return first._fused(torch.stack([m.weight_in for m in layers]), torch.stack([m.weight_out for m in layers]), h)


def _nonlinearity(layers: Sequence[GatedNonlinearity], h: torch.Tensor) -> torch.Tensor:
    first = layers[0]
    if isinstance(first, RPPGatedNonlinearity):
        return first._gated_t(h, torch.stack([m.weight_basic for m in layers]).unsqueeze(-1))
    return first.forward_t(h)


def _check(models: list[EMLP]) -> None:
    """Raise unless the models share one architecture (checked once per set of models)."""
    key = tuple(id(m) for m in models)
    hit = _CHECKED.get(key)
    if hit is not None and all(r() is m for r, m in zip(hit, models)):
        return
    first = models[0]
    for m in models[1:]:
        if type(m) is not type(first) or len(m.network) != len(first.network):
            raise ValueError(_MISMATCH)
        for a, b in zip(first.network, m.network):
            ta = [type(x) for x in a.modules()]
            if ta != [type(x) for x in b.modules()] or _signature(a) != _signature(b):
                raise ValueError(_MISMATCH)
    if len(_CHECKED) > 256:
        _CHECKED.clear()
    _CHECKED[key] = [weakref.ref(m) for m in models]


def _signature(layer: nn.Module) -> list[Any]:
    sig: list[Any] = [(n, tuple(p.shape), p.dtype, p.device) for n, p in layer.named_parameters()]
    for mod in layer.modules():
        for attr in ("rep_in", "rep_out", "rep"):
            rep = getattr(mod, attr, None)
            if rep is not None:
                sig.append(repr(rep))
    return sig
