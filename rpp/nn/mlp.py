"""The unconstrained baseline MLP, with the same signature as the equivariant models."""

from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import nn

from .basis import bind_rep
from .hamiltonian import hamiltonian_dynamics
from .priors import gaussian_penalty

__all__ = ["MLP", "MLPH", "Swish"]


def _size(rep: Any, group: Any) -> int:
    if isinstance(rep, int):
        return rep
    return int(bind_rep(rep, group).size())


class Swish(nn.Module):
    """``x * sigmoid(x)``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.silu(x)


class MLP(nn.Module):
    r"""Swish MLP; representations and group only fix the input/output sizes.

    Args:
        rep_in: input representation (or an int size).
        rep_out: output representation (or an int size).
        group: the group (unused except to bind reps that need one).
        ch: hidden width (an int, or a list of widths, one per layer).
        num_layers: number of hidden layers.
        prior_var: variance of a Gaussian prior on all weights for :meth:`prior_penalty`
            (``None``: flat, penalty 0; biases only with ``include_bias=True``).
        device, dtype: as :class:`torch.nn.Linear`.

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*, rep_out.size())``

    Examples::

        >>> MLP(20, 9, None, ch=384, num_layers=3)(torch.randn(500, 20)).shape
        torch.Size([500, 9])
    """

    def __init__(self, rep_in: Any, rep_out: Any, group: Any = None, ch: int | Sequence[int] = 384,
                 num_layers: int = 3, prior_var: float | None = None,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        self.in_features, self.out_features = _size(rep_in, group), _size(rep_out, group)
        self.prior_var = prior_var
        widths = [int(c) for c in ch] if isinstance(ch, (list, tuple)) else num_layers * [int(ch)]
        chs = [self.in_features] + widths
        layers: list[nn.Module] = []
        for a, b in zip(chs, chs[1:]):
            layers += [nn.Linear(a, b, device=device, dtype=dtype), Swish()]
        layers.append(nn.Linear(chs[-1], self.out_features, device=device, dtype=dtype))
        self.net = nn.Sequential(*layers)

    def reset_parameters(self) -> None:
        for m in self.net:
            if isinstance(m, nn.Linear):
                m.reset_parameters()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def prior_penalty(self, include_bias: bool = True) -> torch.Tensor | float:
        """``sum |W|^2 / (2 prior_var)`` over the linear layers (0 for a flat prior)."""
        ps = [m.weight for m in self.net if isinstance(m, nn.Linear)]
        if include_bias:
            ps += [m.bias for m in self.net if isinstance(m, nn.Linear)]
        return gaussian_penalty(ps, self.prior_var)

    def extra_repr(self) -> str:
        return f"prior_var={self.prior_var}"


class MLPH(MLP):
    r"""MLP energy model for HNNs: ``forward(z)`` returns ``H(z)`` of shape ``(*,)``.

    Same arguments as :class:`MLP`; ``rep_out`` defaults to 1.

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*,)``; :meth:`dynamics`: ``(*, rep_in.size())``
    """

    def __init__(self, rep_in: Any, rep_out: Any = 1, group: Any = None, ch: int | Sequence[int] = 384,
                 num_layers: int = 3, **kw: Any) -> None:
        super().__init__(rep_in, rep_out, group, ch, num_layers, **kw)

    def H(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z).sum(-1)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.H(z)

    def dynamics(self, z: torch.Tensor, create_graph: bool | None = None) -> torch.Tensor:
        """``J grad H(z)``."""
        return hamiltonian_dynamics(self.H, z, create_graph=create_graph)
