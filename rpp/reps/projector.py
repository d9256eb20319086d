"""Lazy orthogonal projector onto an invariant subspace given by blocks."""
from __future__ import annotations

import torch

from .blocks import InvariantBlock

__all__ = ["EquivariantProjector"]


class EquivariantProjector:
    """Applies Q Q^T without forming it: ``P @ x`` for x of shape (size,) or (size, n), any float dtype.
    ``.shape``, ``.rank`` (dimension of the subspace), ``.to_dense()`` for small sizes."""

    def __init__(self, size: int, blocks: list[InvariantBlock]):
        self.size = int(size)
        self.blocks = blocks

    @property
    def shape(self) -> tuple[int, int]:
        return (self.size, self.size)

    @property
    def rank(self) -> int:
        return sum(b.n_params for b in self.blocks)

    def __matmul__(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(x)
        vec = x.ndim == 1
        X = x[:, None] if vec else x
        if X.ndim != 2 or X.shape[0] != self.size:
            raise ValueError(f"projector of shape {self.shape} cannot act on {tuple(x.shape)}")
        if not X.is_floating_point():
            X = X.to(torch.float64)
        out = torch.zeros_like(X)
        for b in self.blocks:
            Q = b.basis.to(X.dtype)
            Xb = X[b.index]                                  # (m, d, n)
            C = torch.einsum("mdn,dk->mkn", Xb, Q)
            out[b.index] = torch.einsum("mkn,dk->mdn", C, Q)
        return out[:, 0] if vec else out

    def __rmatmul__(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(x)
        return (self @ x.T).T if x.ndim == 2 else self @ x

    def to_dense(self, max_size: int = 8192) -> torch.Tensor:
        """Dense (size, size) float64 matrix (refuses above ``max_size``)."""
        if self.size > max_size:
            raise ValueError(f"refusing to densify a {self.size}x{self.size} projector (max_size={max_size})")
        return self @ torch.eye(self.size, dtype=torch.float64)

    def __repr__(self) -> str:
        return f"EquivariantProjector(size={self.size}, rank={self.rank}, blocks={len(self.blocks)})"
