"""EMLP (Finzi, Welling, Wilson 2021) and its residual-pathway version RPP-EMLP (Finzi et al. 2021)."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import torch
from torch import nn

from .basis import bind_rep
from .bilinear import BiLinear
from .gated import GatedNonlinearity, RPPGatedNonlinearity, gated
from .hamiltonian import hamiltonian_dynamics
from .linear import EquivariantLinear, RPPLinear, _frozen, frozen_active
from .priors import DEFAULT_BASIC_PRIOR_VAR, DEFAULT_EQUIV_PRIOR_VAR, prior_penalty

__all__ = ["EMLPBlock", "EMLP", "RPPEMLP", "EMLPH", "RPPEMLPH", "hidden_reps"]


def hidden_reps(ch: int | Any | Sequence[int | Any], group: Any, num_layers: int) -> list[Any]:
    """Hidden representations: ``int`` -> ``uniform_rep(ch, group)`` for every layer, a rep -> that
    rep for every layer, a sequence -> one entry (int or rep) per layer (``num_layers`` ignored).

    For groups acting on R^1 (e.g. a mirror acting by -1) tensor powers of V repeat V and Scalar, so
    the allocation is capped at rank 1 (half scalars, half V) instead of ranks 0..ch-1.
    """
    from rpp.reps import uniform_rep

    max_rank = 1 if getattr(group, "d", None) == 1 else None

    def one(c: Any) -> Any:
        return uniform_rep(int(c), group, max_rank=max_rank) if isinstance(c, int) else bind_rep(c, group)

    if isinstance(ch, (list, tuple)):
        return [one(c) for c in ch]
    return [one(ch)] * num_layers


def _features_first(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """``fn`` (features-first, ``(in, batch) -> (out, batch)``) on ``x`` ``(*, in)``: one transpose in, one
    out, so that the bilinear layers' per-sample products are vectorised over the batch in between."""
    lead = x.shape[:-1]
    h = fn(x.reshape(-1, x.shape[-1]).t())
    return h.t().reshape(*lead, h.shape[0])


class EMLPBlock(nn.Module):
    r"""EMLP block: equivariant linear to ``gated(rep_out)``, bilinear (added), gated nonlinearity.

    ``y = act(lin + bilinear(lin))`` with ``lin = linear(x)`` (emlp's ``EMLPBlock``). With
    ``rpp=True`` the linear layer is an :class:`RPPLinear` and the nonlinearity an
    :class:`RPPGatedNonlinearity`; the bilinear layer stays equivariant (as the original
    ``MixedEMLPBlock``).

    Args:
        rep_in, rep_out: input and output representations.
        group: the symmetry group.
        rpp: use residual pathway layers.
        equiv_prior_var, basic_prior_var: prior variances of the RPP layers (``equiv_prior_var``
            also applies to the equivariant coefficients of a non-RPP block; ``None``: flat).
        bilinear_rank: rank of the bilinear layer's paths (:class:`BiLinear`; ``None``: emlp's
            full family, ~3x its cost).
        bilinear_prior_var: prior variance of the bilinear layer's parameters (``None``: flat).

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*, rep_out.size())``
    """

    def __init__(self, rep_in: Any, rep_out: Any, group: Any, rpp: bool = False,
                 equiv_prior_var: float | None = None, basic_prior_var: float = DEFAULT_BASIC_PRIOR_VAR,
                 bilinear_rank: int | None = 1, bilinear_prior_var: float | None = None,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        factory = {"device": device, "dtype": dtype}
        grep = gated(rep_out)
        if rpp:
            self.linear: EquivariantLinear = RPPLinear(rep_in, grep, equiv_prior_var=equiv_prior_var,
                                                       basic_prior_var=basic_prior_var, **factory)
            self.nonlinearity: GatedNonlinearity = RPPGatedNonlinearity(rep_out, basic_prior_var, **factory)
        else:
            self.linear = EquivariantLinear(rep_in, grep, prior_var=equiv_prior_var, **factory)
            self.nonlinearity = GatedNonlinearity(rep_out)
        self.bilinear = BiLinear(grep, grep, group, rank=bilinear_rank, prior_var=bilinear_prior_var, **factory)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        return self.forward_t(x.reshape(-1, x.shape[-1]).t()).t().reshape(*lead, -1)

    def forward_t(self, xt: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` on features-first activations: ``(in, batch) -> (out, batch)``."""
        lin = self.linear.forward_t(xt)
        return self.nonlinearity.forward_t(lin + self.bilinear.forward_t(lin))

    def frozen_forward_t(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """:meth:`forward_t` as a plain function of the activations, this moment's weights bound in."""
        linear, bilinear = self.linear.frozen_forward_t(), self.bilinear.frozen_forward_t(residual=True)
        act = self.nonlinearity.frozen_forward_t()
        return lambda xt: act(bilinear(linear(xt)))


class EMLP(nn.Module):
    r"""Equivariant MLP: ``num_layers`` :class:`EMLPBlock`\ s and an equivariant linear head.

    Args:
        rep_in: input representation (or a rep still to be called with ``group``).
        rep_out: output representation.
        group: the symmetry group.
        ch: hidden channels: an int (spread over tensor ranks by ``rpp.reps.uniform_rep``), a rep,
            or a list of either, one per layer.
        num_layers: number of hidden blocks.
        equiv_prior_var: prior variance of the equivariant coefficients for
            :meth:`prior_penalty` (``None``: flat prior, penalty 0).
        bilinear_rank: rank of the bilinear layers (see :class:`BiLinear`; ``None``: emlp's family).
        bilinear_prior_var: prior variance of the bilinear layers' parameters (``None``: flat).
        device, dtype: where and in which precision to build the parameters.

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*, rep_out.size())``

    Examples::

        >>> G = O(3)                                                 # doctest: +SKIP
        >>> model = EMLP(5 * Scalar + 5 * V, V ** 2, G, ch=384, num_layers=3)
        >>> model(torch.randn(500, 20)).shape
        torch.Size([500, 9])
    """

    _rpp = False

    def __init__(self, rep_in: Any, rep_out: Any, group: Any, ch: Any = 384, num_layers: int = 3,
                 equiv_prior_var: float | None = None,
                 bilinear_rank: int | None = 1, bilinear_prior_var: float | None = None,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        self.rep_in, self.rep_out, self.G = bind_rep(rep_in, group), bind_rep(rep_out, group), group
        self.equiv_prior_var = equiv_prior_var
        basic_prior_var = getattr(self, "basic_prior_var", DEFAULT_BASIC_PRIOR_VAR)  # set first by RPPEMLP
        reps = [self.rep_in] + hidden_reps(ch, group, num_layers)
        kw = {"equiv_prior_var": equiv_prior_var, "device": device, "dtype": dtype}
        blocks: list[nn.Module] = [EMLPBlock(a, b, group, rpp=self._rpp, basic_prior_var=basic_prior_var,
                                             bilinear_rank=bilinear_rank, bilinear_prior_var=bilinear_prior_var,
                                             **kw)
                                   for a, b in zip(reps, reps[1:])]
        if self._rpp:
            head: nn.Module = RPPLinear(reps[-1], self.rep_out, equiv_prior_var=equiv_prior_var,
                                        basic_prior_var=basic_prior_var, device=device, dtype=dtype)
        else:
            head = EquivariantLinear(reps[-1], self.rep_out, prior_var=equiv_prior_var, device=device, dtype=dtype)
        self.network = nn.Sequential(*blocks, head)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # is_compiling first: a compiled graph must not guard on frozen_weights' thread-local depth
        if not torch.compiler.is_compiling() and frozen_active() and not torch.is_grad_enabled():
            return _features_first(self._frozen_plan(), x)
        return _features_first(self._forward_t, x)

    def _forward_t(self, h: torch.Tensor) -> torch.Tensor:
        for layer in self.network:
            h = layer.forward_t(h)
        return h

    def frozen_forward(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """:meth:`forward` with this moment's weights bound in: a plain function of dense matrices that
        no later parameter change reaches (gradients do not flow through it). For many calls between
        two updates, as an RPP actor's at every env step: build it once after each update."""
        with torch.no_grad():
            plan = self._build_plan()
        return lambda x: _features_first(plan, x)

    def _frozen_plan(self) -> Callable[[torch.Tensor], torch.Tensor]:
        # Inside frozen_weights the whole network is one function of dense matrices, rebuilt only when
        # a parameter changes: acting at batch 1 then costs a few small GEMMs, not a module tree's calls
        params = _frozen(self, "params", (), lambda: tuple(self.parameters()))
        return _frozen(self, "plan", params, self._build_plan)

    def _build_plan(self) -> Callable[[torch.Tensor], torch.Tensor]:
        steps = [layer.frozen_forward_t() for layer in self.network]

        def plan(h: torch.Tensor) -> torch.Tensor:
            for step in steps:
                h = step(h)
            return h

        return plan

    def prior_penalty(self, include_bias: bool = True) -> torch.Tensor | float:
        """Negative log prior up to a constant (see :mod:`rpp.nn.priors` for what is included)."""
        return prior_penalty(self, include_bias=include_bias)

    def reset_parameters(self) -> None:
        for m in self.modules():
            if m is not self and hasattr(m, "reset_parameters"):
                m.reset_parameters()

    def extra_repr(self) -> str:
        return f"in={int(self.rep_in.size())}, out={int(self.rep_out.size())}"


class RPPEMLP(EMLP):
    r"""Residual pathway prior EMLP (the original ``MixedEMLP``).

    Every linear layer is ``A + B`` (:class:`RPPLinear`), every gated nonlinearity has a free swish
    path (:class:`RPPGatedNonlinearity`), bilinear layers stay equivariant. With the free parts at
    zero it computes exactly the :class:`EMLP` function. Train with
    ``loss = mse + model.prior_penalty() / n_train``.

    Args:
        rep_in, rep_out, group, ch, num_layers, bilinear_rank, bilinear_prior_var, device, dtype: as
            :class:`EMLP`.
        equiv_prior_var: ``s_eq^2`` (default 1e6).
        basic_prior_var: ``s_basic^2`` (default 3).

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*, rep_out.size())``

    Examples::

        >>> model = RPPEMLP(rep_in, rep_out, group, ch=384, num_layers=3,   # doctest: +SKIP
        ...                 equiv_prior_var=1e6, basic_prior_var=3.0)
        >>> loss = mse(model(x), y) + model.prior_penalty() / n_train
    """

    _rpp = True

    def __init__(self, rep_in: Any, rep_out: Any, group: Any, ch: Any = 384, num_layers: int = 3,
                 equiv_prior_var: float = DEFAULT_EQUIV_PRIOR_VAR, basic_prior_var: float = DEFAULT_BASIC_PRIOR_VAR,
                 bilinear_rank: int | None = 1, bilinear_prior_var: float | None = None,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        self.basic_prior_var = basic_prior_var  # a plain attribute may precede Module.__init__; EMLP reads it
        super().__init__(rep_in, rep_out, group, ch, num_layers, equiv_prior_var=equiv_prior_var,
                         bilinear_rank=bilinear_rank, bilinear_prior_var=bilinear_prior_var, device=device,
                         dtype=dtype)

    def free_parameters(self) -> list[nn.Parameter]:
        """The non-equivariant parameters (free weights, free biases, free nonlinearity gains)."""
        return [p for n, p in self.named_parameters() if n.endswith(("weight_basic", "bias_basic"))]

    @torch.no_grad()
    def zero_free_(self) -> "RPPEMLP":
        """Set the free pathway to 0 (the model then computes an EMLP function)."""
        for p in self.free_parameters():
            p.zero_()
        return self


class _HamiltonianMixin:
    """``forward(z)`` is the energy ``H(z)`` of shape ``(*,)``; :meth:`dynamics` is ``J grad H``."""

    def H(self, z: torch.Tensor) -> torch.Tensor:
        return EMLP.forward(self, z).sum(-1)  # type: ignore[arg-type]

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.H(z)

    def dynamics(self, z: torch.Tensor, create_graph: bool | None = None) -> torch.Tensor:
        """Hamiltonian vector field ``dz/dt = J grad H(z)`` for ``z = (q, p)`` of shape ``(*, 2n)``."""
        return hamiltonian_dynamics(self.H, z, create_graph=create_graph)


class EMLPH(_HamiltonianMixin, EMLP):
    r"""EMLP with a scalar (Hamiltonian) head, for HNNs (emlp's ``EMLPH``).

    Same arguments as :class:`EMLP`; ``rep_out`` defaults to the scalar rep.

    Shape:
        - Input: ``(*, rep_in.size())`` (``z = (q, p)``)
        - Output: ``(*,)`` energies; :meth:`dynamics` returns ``(*, rep_in.size())``
    """

    def __init__(self, rep_in: Any, rep_out: Any = None, group: Any = None, ch: Any = 384,
                 num_layers: int = 3, **kw: Any) -> None:
        if rep_out is None:
            from rpp.reps import Scalar
            rep_out = Scalar
        super().__init__(rep_in, rep_out, group, ch, num_layers, **kw)


class RPPEMLPH(_HamiltonianMixin, RPPEMLP):
    r"""RPP-EMLP with a scalar (Hamiltonian) head (the original ``MixedEMLPH``).

    Same arguments as :class:`RPPEMLP`; ``rep_out`` defaults to the scalar rep.

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*,)``
    """

    def __init__(self, rep_in: Any, rep_out: Any = None, group: Any = None, ch: Any = 384,
                 num_layers: int = 3, **kw: Any) -> None:
        if rep_out is None:
            from rpp.reps import Scalar
            rep_out = Scalar
        super().__init__(rep_in, rep_out, group, ch, num_layers, **kw)
