"""Block-sparse description of equivariant maps and invariant vectors.

Equal atoms are grouped (each distinct (out-atom, in-atom) pair is solved once) and the bases
are never expanded into a dense basis of the whole Hom space unless asked.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .representation import Atom, Rep
from .solver import invariant_basis

__all__ = ["HomBlock", "InvariantBlock", "hom_blocks", "invariant_blocks", "group_components",
           "assemble_hom_basis", "assemble_invariant_basis", "hom_to_invariant_blocks"]


@dataclass(frozen=True, eq=False)
class HomBlock:
    """All equivariant maps between copies of ``in_atom`` and copies of ``out_atom``:
    ``W[out_index[a][:, None], in_index[b][None, :]] = sum_k c[a, b, k] * basis[:, :, k]``."""
    out_atom: Atom
    in_atom: Atom
    out_index: torch.Tensor  # (m_out, d_out) long
    in_index: torch.Tensor   # (m_in, d_in) long
    basis: torch.Tensor      # (d_out, d_in, k) float64, orthonormal as vectors of length d_out*d_in

    @property
    def k(self) -> int:
        return self.basis.shape[-1]

    @property
    def n_params(self) -> int:
        """Number of free coefficients m_out * m_in * k."""
        return self.out_index.shape[0] * self.in_index.shape[0] * self.k


@dataclass(frozen=True, eq=False)
class InvariantBlock:
    """All invariant vectors supported on copies of ``atom``: ``x[index[a]] = sum_k c[a, k] basis[:, k]``."""
    atom: Atom
    index: torch.Tensor  # (m, d) long
    basis: torch.Tensor  # (d, k) float64, orthonormal columns

    @property
    def k(self) -> int:
        return self.basis.shape[-1]

    @property
    def n_params(self) -> int:
        return self.index.shape[0] * self.k


def group_components(rep: Rep) -> list[tuple[Atom, torch.Tensor]]:
    """Distinct atoms of ``rep`` (order of first appearance) with the stacked positions (m, d) of all copies."""
    groups: dict[Atom, list[torch.Tensor]] = {}
    for a, idx in rep.component_indices():
        groups.setdefault(a, []).append(idx)
    return [(a, torch.stack(ix)) for a, ix in groups.items()]


def _check(rep: Rep, what: str):
    if not isinstance(rep, Rep):
        raise TypeError(f"{what} must be a Rep, got {type(rep).__name__}")
    rep._require_bound()


def hom_blocks(rep_in: Rep, rep_out: Rep) -> list[HomBlock]:
    """Blocks spanning all equivariant linear maps rep_in -> rep_out (W: (rep_out.size(), rep_in.size())).
    One block per pair of distinct (out atom, in atom) with a non-zero Hom space; blocks are
    ordered by out atom, then in atom, in order of first appearance."""
    _check(rep_in, "rep_in")
    _check(rep_out, "rep_out")
    if rep_in.G != rep_out.G:
        raise ValueError(f"rep_in is a rep of {rep_in.G!r} but rep_out of {rep_out.G!r}; view both as reps of "
                         f"one group first, e.g. rep.lift(BlockProduct(G1, G2), factor=i)")
    gin, gout = group_components(rep_in), group_components(rep_out)
    blocks = []
    for ao, io in gout:
        for ai, ii in gin:
            Q = invariant_basis(ao._tensor(ai.dual()))
            if Q.shape[1] == 0:
                continue
            blocks.append(HomBlock(ao, ai, io, ii, Q.reshape(ao.size(), ai.size(), Q.shape[1])))
    return blocks


def invariant_blocks(rep: Rep) -> list[InvariantBlock]:
    """Blocks spanning all invariant vectors of ``rep`` (e.g. an equivariant bias)."""
    _check(rep, "rep")
    out = []
    for a, idx in group_components(rep):
        Q = invariant_basis(a)
        if Q.shape[1]:
            out.append(InvariantBlock(a, idx, Q))
    return out


def hom_to_invariant_blocks(n_in: int, blocks: list[HomBlock]) -> list[InvariantBlock]:
    """The same space as invariant blocks of Hom(rep_in, rep_out) vectorised row-major."""
    out = []
    for b in blocks:
        idx = (b.out_index[:, None, :, None] * n_in + b.in_index[None, :, None, :])
        mo, mi, do, di = idx.shape
        out.append(InvariantBlock(b.out_atom._tensor(b.in_atom.dual()), idx.reshape(mo * mi, do * di),
                                  b.basis.reshape(do * di, -1)))
    return out


def assemble_invariant_basis(n: int, blocks: list[InvariantBlock]) -> torch.Tensor:
    """Dense (n, K) basis from invariant blocks; columns ordered by block, copy, basis vector."""
    K = sum(b.n_params for b in blocks)
    Q = torch.zeros(n, K, dtype=torch.float64)
    off = 0
    for b in blocks:
        m, d = b.index.shape
        k = b.k
        cols = off + torch.arange(m * k).reshape(m, 1, k)
        Q[b.index[:, :, None].expand(m, d, k), cols.expand(m, d, k)] = b.basis[None].expand(m, d, k)
        off += m * k
    return Q


def assemble_hom_basis(n_in: int, n_out: int, blocks: list[HomBlock]) -> torch.Tensor:
    """Dense (n_out * n_in, K) basis of equivariant maps, columns W.reshape(-1); ordered by block, then
    (a, b, k) as in the block's coefficients c[a, b, k]."""
    return assemble_invariant_basis(n_out * n_in, hom_to_invariant_blocks(n_in, blocks))
