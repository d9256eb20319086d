"""Gated nonlinearities (emlp's ``GatedNonlinearity``) and their residual-pathway version."""

from __future__ import annotations

from typing import Any, Callable

import torch
from torch import nn

from .priors import DEFAULT_BASIC_PRIOR_VAR, RPP_INIT_SCALE, PriorGroups, PriorLayer

__all__ = ["swish", "gated", "gate_indices", "num_gates", "GatedNonlinearity", "RPPGatedNonlinearity"]


def swish(x: torch.Tensor) -> torch.Tensor:
    """``x * sigmoid(x)`` (SiLU)."""
    return torch.nn.functional.silu(x)


def _components(rep: Any) -> list[tuple[Any, torch.Tensor]]:
    return [(atom, torch.as_tensor(idx, dtype=torch.long)) for atom, idx in rep.component_indices()]


def _is_scalar(atom: Any) -> bool:
    """Whether the component gates itself: a scalar, or (as emlp's ``gated``) a permutation rep, on
    which a pointwise nonlinearity is already equivariant (e.g. the T(1) of Z(2) in the MuJoCo nets)."""
    return bool(getattr(atom, "is_scalar", False)) or is_permutation(atom)


def is_permutation(rep: Any) -> bool:
    """True when every group element acts on ``rep`` by a permutation matrix (finite groups only)."""
    G = getattr(rep, "G", None)
    if G is None or getattr(G, "lie_algebra", torch.zeros(0)).shape[0] or not len(G.discrete_generators):
        return False
    key = id(rep)
    hit = _PERM_CACHE.get(key)
    if hit is not None and hit[0] is rep:
        return hit[1]
    ok = True
    for g in G.discrete_generators:
        m = torch.as_tensor(rep.rho(g), dtype=torch.float64)
        if not (((m == 0) | (m == 1)).all() and (m.sum(0) == 1).all() and (m.sum(1) == 1).all()):
            ok = False
            break
    _PERM_CACHE[key] = (rep, ok)
    return ok


_PERM_CACHE: dict[int, tuple[Any, bool]] = {}


def num_gates(rep: Any) -> int:
    """Number of components of ``rep`` that need a gate scalar (neither scalar nor permutation)."""
    return sum(1 for atom, _ in _components(rep) if not _is_scalar(atom))


def gated(rep: Any) -> Any:
    """One scalar gate per non-scalar component of ``rep``, followed by ``rep``: the input layout
    of a :class:`GatedNonlinearity` (``num_gates(rep)`` gates in component order, then the values).

    (emlp puts the gates last; putting them first keeps all scalars of a layer contiguous when
    ``rep`` starts with its scalars, as ``uniform_rep`` does, which saves copies in every layer.)
    """
    n = num_gates(rep)
    if n == 0:
        return rep
    from rpp.reps import Scalar

    scalar = Scalar(rep.G) if getattr(rep, "G", None) is not None else Scalar
    out = n * scalar + rep
    if int(out.size()) != int(rep.size()) + n:
        raise ValueError("n*Scalar + rep is not a concatenation; gated layouts need one")
    return out


def gate_indices(rep: Any) -> torch.Tensor:
    """For each coordinate of ``rep``, the coordinate of ``gated(rep)`` whose sigmoid gates it.

    Scalars and permutation components gate themselves (so the gated nonlinearity is swish on them);
    the ``j``-th other component (in ``rep.component_indices()`` order) is gated by coordinate ``j``.
    """
    n = num_gates(rep)
    idx = torch.arange(int(rep.size())) + n
    j = 0
    for atom, pos in _components(rep):
        if not _is_scalar(atom):
            idx[pos] = j
            j += 1
    return idx


class GatedNonlinearity(nn.Module):
    r"""``sigmoid(gate) * value`` per component: swish on scalars, scalar-gated otherwise.

    Args:
        rep: the representation of the output (the input is ``gated(rep)``: one gate scalar per
            non-scalar component, followed by ``rep``).

    Shape:
        - Input: ``(*, gated(rep).size())``
        - Output: ``(*, rep.size())``

    Examples::

        >>> act = GatedNonlinearity(uniform_rep(64, O(3)))      # doctest: +SKIP
        >>> act(torch.randn(10, gated(act.rep).size())).shape
    """

    def __init__(self, rep: Any) -> None:
        super().__init__()
        self.rep = rep
        self.size = int(rep.size())
        self.num_gates = num_gates(rep)
        self.register_buffer("gates", gate_indices(rep), persistent=False)
        # every component gates itself (scalars, permutation reps): the gather is the identity
        self._self_gated = self.num_gates == 0

    def _gate_values(self, t: torch.Tensor, dim: int) -> torch.Tensor:
        return t if self._self_gated else t.index_select(dim, self.gates)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self._gate_values(x, -1)) * x[..., self.num_gates:]

    def forward_t(self, xt: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` on features-first activations ``(gated(rep).size(), batch)`` (or a stack of
        them, ``(k, gated(rep).size(), batch)``)."""
        if self._self_gated:  # x sigmoid(x) as one op (and one in the backward)
            return torch.nn.functional.silu(xt)
        # a split, not a slice: its backward concatenates instead of filling a zero buffer per slice
        _, v = torch.split(xt, [self.num_gates, self.size], dim=-2)
        return v * torch.sigmoid(self._gate_values(xt, -2))

    def frozen_forward_t(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """:meth:`forward_t` as a plain function (no parameters to bind: the method itself)."""
        return self.forward_t

    def extra_repr(self) -> str:
        return f"size={self.size}, gates={self.num_gates}"


class RPPGatedNonlinearity(PriorLayer, GatedNonlinearity):
    r"""Gated nonlinearity plus a free path: ``sigmoid(gate) * x + g * swish(x)``.

    ``swish`` acts elementwise on every coordinate of the (non-gate) input, which is not
    equivariant for non-scalar components; the per-coordinate gains ``g`` (``weight_basic``,
    initialised at ``1e-3`` as in the original ``RPPGatedNonlinearity``) carry the prior
    ``N(0, basic_prior_var)``. With ``g = 0`` this is exactly :class:`GatedNonlinearity`.

    Args:
        rep: output representation (the input is ``gated(rep)``).
        basic_prior_var: ``s_basic^2`` for ``g``.

    Shape:
        - Input: ``(*, gated(rep).size())``
        - Output: ``(*, rep.size())``
    """

    def __init__(self, rep: Any, basic_prior_var: float = DEFAULT_BASIC_PRIOR_VAR,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__(rep)
        self.basic_prior_var = basic_prior_var
        self.weight_basic = nn.Parameter(torch.empty(self.size, device=device, dtype=dtype or torch.get_default_dtype()))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        with torch.no_grad():
            self.weight_basic.fill_(RPP_INIT_SCALE)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_t(x.reshape(-1, x.shape[-1]).t()).t().reshape(*x.shape[:-1], self.size)

    def forward_t(self, xt: torch.Tensor) -> torch.Tensor:
        return self._gated_t(xt, self.weight_basic.unsqueeze(-1))

    def _gated_t(self, xt: torch.Tensor, gain: torch.Tensor) -> torch.Tensor:
        """:meth:`forward_t` with the free gains ``gain`` ``(size, 1)``, or ``(k, size, 1)`` for ``k``
        layers' stacked activations ``(k, gated(rep).size(), batch)`` (rpp.nn.stacked)."""
        if self._self_gated:  # every component gates itself: v (s + g s) = swish(v) (1 + g), three ops
            return torch.nn.functional.silu(xt) * (1.0 + gain)
        # v * (sigmoid(gate) + g * sigmoid(v)): one sigmoid serves both paths (scalars gate themselves),
        # cheaper than a separate swish under double backward
        s = torch.sigmoid(xt)
        _, v = torch.split(xt, [self.num_gates, self.size], dim=-2)
        _, s_v = torch.split(s, [self.num_gates, self.size], dim=-2)
        return v * torch.addcmul(self._gate_values(s, -2), gain, s_v)

    def frozen_forward_t(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """:meth:`forward_t` as a plain function; self-gated, with this moment's ``1 + g`` bound in."""
        if not self._self_gated:
            return self.forward_t
        gain = (1.0 + self.weight_basic.detach()).unsqueeze(1)
        return lambda xt: torch.nn.functional.silu(xt).mul_(gain)

    def own_prior_groups(self, include_bias: bool = True) -> PriorGroups:
        """This module's parameters under a prior, as ``(variance, tensors)`` groups."""
        return [(self.basic_prior_var, [self.weight_basic])]

    def extra_repr(self) -> str:
        return super().extra_repr() + f", basic_prior_var={self.basic_prior_var}"
