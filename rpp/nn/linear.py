"""Equivariant linear layers and their residual-pathway (RPP) version ``W = A + B``."""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterator

import torch
import torch.nn.functional as F
from torch import nn

from .basis import HomBasis
from .priors import DEFAULT_BASIC_PRIOR_VAR, DEFAULT_EQUIV_PRIOR_VAR, RPP_INIT_SCALE, PriorGroups, PriorLayer

__all__ = ["EquivariantLinear", "RPPLinear", "frozen_weights"]


_FROZEN = threading.local()


@contextmanager
def frozen_weights() -> Iterator[None]:
    """Within this block (gradients off), layers assemble their dense weights once and reuse them.

    For calling a network many times between parameter updates, e.g. an RPP actor over whole
    evaluation episodes: an :class:`EquivariantLinear` otherwise rebuilds its matrix from the basis
    every call. Reuse is also keyed on each parameter's identity and version counter, but a fused
    optimiser step (``torch.optim.Adam(fused=True)``) updates parameters without bumping it: do not
    update parameters inside the block. The cache is dropped on exit.

    Examples::

        >>> with torch.no_grad(), frozen_weights():                # doctest: +SKIP
        ...     returns = [run_episode(policy) for _ in range(10)]
    """
    depth = getattr(_FROZEN, "depth", 0)
    _FROZEN.depth = depth + 1
    try:
        yield
    finally:
        _FROZEN.depth = depth
        if depth == 0:
            for cache in list(getattr(_FROZEN, "caches", ())):
                cache.clear()
            _FROZEN.caches = []


def frozen_active() -> bool:
    """Whether a :func:`frozen_weights` block is open (in this thread)."""
    return bool(getattr(_FROZEN, "depth", 0))


def _frozen(module: nn.Module, name: str, tensors: tuple, build):
    """``build()``, or inside :func:`frozen_weights` (gradients off) the value built for the same tensors."""
    # is_compiling first: a compiled graph must not guard on the thread-local depth (its first use, at
    # the first evaluation, would recompile every graph, and a resumed run would compile a different set)
    if torch.compiler.is_compiling() or not getattr(_FROZEN, "depth", 0) or torch.is_grad_enabled():
        return build()
    key = tuple((t.data_ptr(), t._version, t.device, t.dtype) for t in tensors if t is not None)
    cache = module.__dict__.get("_frozen_cache")
    if cache is None:
        cache = module.__dict__["_frozen_cache"] = {}
    if not cache:
        _FROZEN.__dict__.setdefault("caches", []).append(cache)
    hit = cache.get(name)
    if hit is not None and hit[0] == key:
        return hit[1]
    value = build()
    cache[name] = (key, value)
    return value


def _blocks(flat: torch.Tensor, shapes: list[tuple[int, int, int]]) -> list[torch.Tensor]:
    sizes = [a * b * k for a, b, k in shapes]
    return [v.view(sh) for v, sh in zip(torch.split(flat, sizes), shapes)]


class EquivariantLinear(PriorLayer, nn.Module):
    r"""Linear map ``y = A x + b`` with ``A`` in ``Hom_G(rep_in, rep_out)`` and ``b`` G-invariant.

    ``A`` is parameterised by its coefficients in an orthonormal block basis (``weight_coeff``, one
    flat parameter; :attr:`weight_coeffs` views it as one ``(m_out, m_in, k)`` tensor per block of
    :func:`rpp.reps.hom_blocks`), ``b`` likewise (``bias_coeff``). ``A`` is assembled per forward
    from the blocks (no dense basis). The initialisation is emlp's: an orthogonal matrix projected onto the equivariant subspace, and a
    ``U(0, 1)/sqrt(out)`` bias projected onto the invariants. Unlike :class:`torch.nn.Linear`,
    :meth:`weight` and :meth:`bias` are methods (the dense matrices are derived, not stored).

    Args:
        rep_in: input representation.
        rep_out: output representation.
        bias: learn an equivariant bias.
        prior_var: variance ``s_eq^2`` of the Gaussian prior on the coefficients used by
            :meth:`own_prior_penalty`; ``None`` is a flat prior (no penalty).
        device, dtype: as for :class:`torch.nn.Linear`.

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*, rep_out.size())``

    Examples::

        >>> layer = EquivariantLinear(5 * Scalar + 5 * V, V ** 2)     # doctest: +SKIP
        >>> layer(torch.randn(8, 20)).shape
        torch.Size([8, 9])
    """

    def __init__(self, rep_in: Any, rep_out: Any, bias: bool = True, prior_var: float | None = None,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        factory = {"device": device, "dtype": dtype or torch.get_default_dtype()}
        self.rep_in, self.rep_out = rep_in, rep_out
        self.in_features, self.out_features = int(rep_in.size()), int(rep_out.size())
        self.prior_var = prior_var
        self.weight_basis = HomBasis(rep_out, rep_in, **factory)
        # one flat parameter per basis (few tensors: each costs autograd and optimizer time per step)
        self.weight_coeff = nn.Parameter(torch.empty(self.weight_basis.dim, **factory))
        if bias:
            self.bias_basis = HomBasis(rep_out, None, **factory)
            self.bias_coeff = nn.Parameter(torch.empty(self.bias_basis.dim, **factory))
        else:
            self.bias_basis = None
            self.register_parameter("bias_coeff", None)
        EquivariantLinear.reset_parameters(self)

    @property
    def weight_coeffs(self) -> list[torch.Tensor]:
        """Views of :attr:`weight_coeff` as one ``(m_out, m_in, k)`` tensor per basis block."""
        return _blocks(self.weight_coeff, self.weight_basis.coeff_shapes)

    @property
    def bias_coeffs(self) -> list[torch.Tensor]:
        """Views of :attr:`bias_coeff` per invariant block (empty without bias)."""
        return [] if self.bias_coeff is None else _blocks(self.bias_coeff, self.bias_basis.coeff_shapes)

    def reset_parameters(self) -> None:
        """Projected orthogonal weight and projected ``U(0,1)/sqrt(out)`` bias (as emlp)."""
        with torch.no_grad():
            ref = self.weight_coeff
            if ref.numel():
                raw = torch.empty(self.out_features, self.in_features, dtype=ref.dtype, device=ref.device)
                nn.init.orthogonal_(raw)
                ref.copy_(self.weight_basis.project_flat(raw))
            if self.bias_coeff is not None and self.bias_coeff.numel():
                raw = torch.rand(self.out_features, dtype=ref.dtype, device=ref.device) / math.sqrt(self.out_features)
                self.bias_coeff.copy_(self.bias_basis.project_flat(raw))

    def equivariant_weight(self) -> torch.Tensor:
        """The equivariant weight ``A`` as a dense ``(out, in)`` matrix."""
        return self.weight_basis.assemble(self.weight_coeff)

    def equivariant_bias(self) -> torch.Tensor | None:
        """The invariant bias ``b`` ``(out,)``, or ``None`` without bias."""
        if self.bias_basis is None:
            return None
        return self.bias_basis.assemble(self.bias_coeff)

    def weight(self) -> torch.Tensor:  # noqa: D401 - a method so that it is always current
        """The effective weight used in forward, ``(out, in)`` (built once inside :func:`frozen_weights`)."""
        return _frozen(self, "weight", (self.weight_coeff,), self.equivariant_weight)

    def bias(self) -> torch.Tensor | None:
        """The effective bias used in forward, ``(out,)`` or ``None``."""
        return _frozen(self, "bias", (self.bias_coeff,), self.equivariant_bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(x, self.weight(), self.bias())

    def forward_t(self, xt: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` on features-first activations: ``(in_features, batch) -> (out_features, batch)``."""
        bias = self.bias()
        w = self.weight()
        return w @ xt if bias is None else torch.addmm(bias.unsqueeze(1), w, xt)

    def frozen_forward_t(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """:meth:`forward_t` with this moment's dense weight and bias bound in: a plain function of
        the activations that no later parameter change reaches (for :func:`frozen_weights` blocks)."""
        w, bias = self.weight().detach(), self.bias()
        if bias is None:
            return lambda xt: w @ xt
        b = bias.detach().unsqueeze(1)
        return lambda xt: torch.addmm(b, w, xt)

    def own_prior_groups(self, include_bias: bool = True) -> PriorGroups:
        """This module's parameters under a prior, as ``(variance, tensors)`` groups."""
        params = [self.weight_coeff] + ([self.bias_coeff] if include_bias and self.bias_coeff is not None else [])
        return [(self.prior_var, params)]

    def extra_repr(self) -> str:
        return (f"in_features={self.in_features}, out_features={self.out_features}, "
                f"bias={self.bias_basis is not None}, equivariant_dim={self.weight_basis.dim}, "
                f"prior_var={self.prior_var}")


class RPPLinear(EquivariantLinear):
    r"""Residual pathway linear layer ``y = (A + B) x + b + b_basic``.

    ``A``/``b`` are an :class:`EquivariantLinear`; ``B`` (``weight_basic``, ``(out, in)``) and
    ``b_basic`` (``bias_basic``) are unconstrained. Priors: ``N(0, equiv_prior_var)`` on the
    coefficients of ``A``, ``N(0, basic_prior_var)`` on ``B`` (see :mod:`rpp.nn.priors`). ``B``
    starts at ``1e-3`` times an orthogonal matrix and ``b_basic`` at 0 (the original code's
    ``RPP_SCALE``), so a fresh layer is nearly equivariant.

    Args:
        rep_in: input representation.
        rep_out: output representation.
        bias: learn the biases ``b`` and ``b_basic``.
        equiv_prior_var: ``s_eq^2``.
        basic_prior_var: ``s_basic^2``.
        device, dtype: as for :class:`torch.nn.Linear`.

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*, rep_out.size())``

    Examples::

        >>> layer = RPPLinear(4 * V, 2 * V + Scalar, basic_prior_var=3.0)   # doctest: +SKIP
        >>> loss = layer(x).pow(2).mean() + layer.own_prior_penalty() / n_train
    """

    def __init__(self, rep_in: Any, rep_out: Any, bias: bool = True,
                 equiv_prior_var: float = DEFAULT_EQUIV_PRIOR_VAR,
                 basic_prior_var: float = DEFAULT_BASIC_PRIOR_VAR,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__(rep_in, rep_out, bias=bias, prior_var=equiv_prior_var, device=device, dtype=dtype)
        factory = {"device": device, "dtype": dtype or torch.get_default_dtype()}
        self.basic_prior_var = basic_prior_var
        self.weight_basic = nn.Parameter(torch.empty(self.out_features, self.in_features, **factory))
        self.bias_basic = nn.Parameter(torch.empty(self.out_features, **factory)) if bias else None
        self._reset_basic()

    @property
    def equiv_prior_var(self) -> float | None:
        return self.prior_var

    def _reset_basic(self) -> None:
        with torch.no_grad():
            nn.init.orthogonal_(self.weight_basic)
            self.weight_basic.mul_(RPP_INIT_SCALE)
            if self.bias_basic is not None:
                self.bias_basic.zero_()

    def reset_parameters(self) -> None:
        super().reset_parameters()
        self._reset_basic()

    def weight(self) -> torch.Tensor:
        return _frozen(self, "weight", (self.weight_coeff, self.weight_basic),
                       lambda: self.equivariant_weight() + self.weight_basic)

    def bias(self) -> torch.Tensor | None:
        def build():
            b = self.equivariant_bias()
            return None if b is None else b + self.bias_basic

        return _frozen(self, "bias", (self.bias_coeff, self.bias_basic), build)

    def own_prior_groups(self, include_bias: bool = True) -> PriorGroups:
        basic = [self.weight_basic] + ([self.bias_basic] if include_bias and self.bias_basic is not None else [])
        return super().own_prior_groups(include_bias) + [(self.basic_prior_var, basic)]

    def extra_repr(self) -> str:
        return (f"in_features={self.in_features}, out_features={self.out_features}, "
                f"bias={self.bias_basis is not None}, equivariant_dim={self.weight_basis.dim}, "
                f"equiv_prior_var={self.prior_var}, basic_prior_var={self.basic_prior_var}")
