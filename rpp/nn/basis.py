"""Block-sparse bases of equivariant maps, assembled into dense weights without a dense basis.

``rpp.reps.hom_blocks(rep_in, rep_out)`` describes every equivariant ``W`` as a few blocks: block
``j`` fills the rows ``out_index[a]`` and columns ``in_index[b]`` of ``W`` with
``sum_k c[a, b, k] basis[:, :, k]`` for free coefficients ``c`` of shape ``(m_out, m_in, k)``.
:class:`HomBasis` keeps those blocks as buffers and turns coefficients into ``W`` either with one
gather-multiply-scatter over the non-zero entries of all blocks (just a gather and a scale where each
entry of ``W`` comes from one coefficient, as for permutation reps; when there are at most
``max_sparse_nnz`` of them: a few ops per layer, which matters under double backward) or, for
larger layers, with one small matmul per block and a concatenation of the block values in ``W``'s
own order (one precomputed gather where the components are scattered). Memory stays
``O(out * in + nnz)`` however large the space of equivariant maps, never the ``(out*in, dim)``
dense basis.

Each block's basis is orthonormalised (Frobenius inner product over ``(d_out, d_in)``), so
``|c|^2 == |W|_F^2``: a Gaussian prior on the coefficients is the isotropic Gaussian on the
equivariant subspace, and :meth:`HomBasis.project` is the orthogonal projection onto it.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch import nn

from rpp.reps import hom_blocks, invariant_blocks

__all__ = ["HomBasis", "bind_rep"]


def bind_rep(rep: Any, group: Any = None) -> Any:
    """``rep`` as a concrete representation: reps still waiting for a group are called with it."""
    if group is not None and callable(rep) and not _is_concrete(rep):
        return rep(group)
    return rep


def _is_concrete(rep: Any) -> bool:
    if hasattr(rep, "is_bound"):
        return bool(rep.is_bound)
    try:
        rep.size()
    except Exception:
        return False
    return True


def _orthonormal(basis: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (columns) of the span of ``basis`` (n, k), deterministic."""
    if basis.shape[1] == 0:
        return basis
    if np.abs(basis.T @ basis - np.eye(basis.shape[1])).max() < 1e-12:
        return basis  # already orthonormal (the solver's canonical bases are)
    q, r = np.linalg.qr(basis)
    diag = np.abs(np.diag(r))
    if diag.size and diag.min() > tol * max(diag.max(), 1.0):
        return q * np.sign(np.where(np.diag(r) == 0, 1.0, np.diag(r)))[None, :]
    u, s, _ = np.linalg.svd(basis, full_matrices=False)
    rank = int((s > tol * max(s.max(), 1.0)).sum())
    return u[:, :rank]


SNAP_TOL = 1e-10
"""Basis entries below ``SNAP_TOL`` times the largest one are solver round-off and are set to 0."""


def _snap(q: np.ndarray, tol: float = SNAP_TOL) -> np.ndarray:
    """``q`` with its round-off entries (``|q| < tol * max|q|``) set to exactly 0.

    The solver's bases carry ~1e-16 noise (and values down to 1e-60) where the exact basis is 0.
    Kept, it makes every assembled ``W`` dense with tiny entries, and products of those with small
    gradients are subnormal floats, which are 10-100x slower in every GEMM of a (double) backward.
    The orthonormal columns change by at most ``sqrt(n) * tol``.
    """
    if q.size == 0:
        return q
    q = q.copy()
    q[np.abs(q) < tol * max(float(np.abs(q).max()), 1.0)] = 0.0
    return q


class HomBasis(nn.Module):
    """Orthonormal block basis of ``Hom_G(rep_in, rep_out)`` (or of the invariants of ``rep_out``).

    Args:
        rep_out: output representation (rows of ``W``).
        rep_in: input representation (columns); ``None`` for the invariant vectors of ``rep_out``
            (bias vectors, ``W`` of shape ``(out, 1)``).
        dtype: dtype of the basis buffers (float64 master copies are kept, so ``.to(float64)``
            after building in float32 restores full precision).

    Shape:
        - coefficients: list of ``(m_out, m_in, k)`` tensors (:attr:`coeff_shapes`)
        - :meth:`assemble` output: ``(out, in)`` (``(out,)`` for invariants)

    Examples::

        >>> hb = HomBasis(rep_out, rep_in)                      # doctest: +SKIP
        >>> W = hb.assemble([torch.randn(s) for s in hb.coeff_shapes])
    """

    max_grid_pieces = 256
    """Above this many (row run, column run) pieces, W is placed with one gather instead."""
    use_grid = True
    """Place block values by concatenation when the layout allows (else, or if False, one gather)."""
    use_one_to_one = True
    """Assemble by one gather when each entry of W comes from at most one coefficient."""
    max_sparse_nnz = 800_000
    """Up to this many nonzero (W entry, coefficient) pairs, :meth:`assemble` is one sparse
    gather-multiply-scatter over all blocks (a few ops instead of several per block; 20 bytes a
    pair, so at most 16 MB); above it (or at 0) the per-block paths."""

    def __init__(self, rep_out: Any, rep_in: Any = None, dtype: torch.dtype | None = None,
                 device: torch.device | str | None = None) -> None:
        super().__init__()
        dtype = dtype or torch.get_default_dtype()
        self.out_size = int(rep_out.size())
        self.invariant = rep_in is None
        self.in_size = 1 if rep_in is None else int(rep_in.size())
        raw = invariant_blocks(rep_out) if rep_in is None else hom_blocks(rep_in, rep_out)

        self.coeff_shapes: list[tuple[int, int, int]] = []
        self._basis64: list[torch.Tensor] = []  # float64 masters on the CPU
        self._out_idx: list[torch.Tensor] = []
        self._in_idx: list[torch.Tensor] = []
        gidx = torch.full((self.out_size * self.in_size,), -1, dtype=torch.long)
        offset = 0
        for blk in raw:
            if rep_in is None:  # InvariantBlock: index (m, d), basis (d, k)
                oi = torch.as_tensor(blk.index, dtype=torch.long)
                ii = torch.zeros((1, 1), dtype=torch.long)
                basis = torch.as_tensor(blk.basis).double().cpu().numpy()[:, None, :]
            else:  # HomBlock: out_index (m_out, d_out), in_index (m_in, d_in), basis (d_out, d_in, k)
                oi = torch.as_tensor(blk.out_index, dtype=torch.long)
                ii = torch.as_tensor(blk.in_index, dtype=torch.long)
                basis = torch.as_tensor(blk.basis).double().cpu().numpy()
            d_out, d_in = oi.shape[1], ii.shape[1]
            q = _snap(_orthonormal(basis.reshape(d_out * d_in, -1))).reshape(d_out, d_in, -1)
            k = q.shape[-1]
            if k == 0 or oi.shape[0] == 0 or ii.shape[0] == 0:
                continue
            m_out, m_in = oi.shape[0], ii.shape[0]
            # flat position in W of element (a, b, d, e) of the block's values (c @ basis^T: (m_out m_in, d_out d_in))
            pos = (oi[:, None, :, None] * self.in_size + ii[None, :, None, :]).reshape(-1)
            if (gidx[pos] >= 0).any():
                raise ValueError("hom_blocks returned overlapping blocks")
            gidx[pos] = offset + torch.arange(pos.numel())
            offset += pos.numel()
            self.coeff_shapes.append((m_out, m_in, k))
            self._basis64.append(torch.from_numpy(np.ascontiguousarray(q)))
            self._out_idx.append(oi)
            self._in_idx.append(ii)
        self.num_blocks = len(self.coeff_shapes)
        self.dim = int(sum(a * b * k for a, b, k in self.coeff_shapes))
        # tracks dtype/device (also when there is no block to hold them)
        self.register_buffer("_ref", torch.empty(0, device=device, dtype=dtype), persistent=False)
        for j, b in enumerate(self._basis64):
            self.register_buffer(f"basis{j}", b.to(device=device, dtype=dtype), persistent=False)
        gidx[gidx < 0] = offset  # the trailing zero of the value vector
        self.register_buffer("gather_index", gidx.to(device), persistent=False)
        self._grid = self._canonical_grid() if self.use_grid else None
        rows, cols, vals = self._sparse_triplets()
        self._sparse = 0 < rows.numel() <= self.max_sparse_nnz
        if self._sparse:
            self._sparse_vals64 = vals
            self.register_buffer("sparse_rows", rows.to(device), persistent=False)
            self.register_buffer("sparse_cols", cols.to(device), persistent=False)
            self.register_buffer("sparse_vals", vals.to(device=device, dtype=dtype), persistent=False)
        # every entry of W from at most one coefficient (permutation reps, e.g. the MuJoCo nets' Z2):
        # W is then a gather and a scale, with no scatter (several times faster, forward and backward)
        n = self.out_size * self.in_size
        self._one_to_one = bool(self._sparse and self.use_one_to_one and bool((rows[1:] != rows[:-1]).all()))
        if self._one_to_one:
            self._full = rows.numel() == n  # no entry is structurally zero: no padding coefficient
            cols1 = torch.full((n,), self.dim, dtype=torch.long)
            cols1[rows] = cols
            vals1 = torch.zeros(n, dtype=torch.float64)
            vals1[rows] = vals
            self._one_vals64 = vals1
            self.register_buffer("one_cols", cols1.to(device), persistent=False)
            self.register_buffer("one_vals", vals1.to(device=device, dtype=dtype), persistent=False)

    def _sparse_triplets(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``W.flatten()[rows] += vals * cat(c.flatten())[cols]`` over the nonzero basis entries of
        every block (sorted by row), i.e. the dense basis of the whole Hom space in sparse form."""
        rows, cols, vals = [], [], []
        off = 0
        for (m_out, m_in, k), q, oi, ii in zip(self.coeff_shapes, self._basis64, self._out_idx, self._in_idx):
            d, e, kk = torch.nonzero(q, as_tuple=True)
            if d.numel() and m_out * m_in * d.numel() <= self.max_sparse_nnz:
                a = torch.arange(m_out)[:, None, None]
                b = torch.arange(m_in)[None, :, None]
                rows.append((oi[a, d] * self.in_size + ii[b, e]).reshape(-1))
                cols.append((off + (a * m_in + b) * k + kk).reshape(-1))
                vals.append(q[d, e, kk].expand(m_out, m_in, -1).reshape(-1))
            elif d.numel():
                return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long), torch.zeros(0)
            off += m_out * m_in * k
            if sum(r.numel() for r in rows) > self.max_sparse_nnz:
                return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long), torch.zeros(0)
        if not rows:
            return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long), torch.zeros(0)
        rows_, cols_, vals_ = torch.cat(rows), torch.cat(cols), torch.cat(vals)
        order = torch.argsort(rows_ * max(self.dim, 1) + cols_)
        return rows_[order].contiguous(), cols_[order].contiguous(), vals_[order].contiguous()

    def _canonical_grid(self) -> dict | None:
        """How the blocks tile ``W``: row and column *segments* (runs of consecutive positions shared
        by the blocks of one out / in atom), so ``W`` is a concatenation of slices of block values and
        zeros in its own order -- no gather. ``None`` if the blocks do not tile ``W`` that way (then
        :meth:`assemble` gathers)."""

        def segments(idxs: list[torch.Tensor], n: int):
            keys: dict[tuple, int] = {}
            members: list[torch.Tensor] = []
            which = []
            for ix in idxs:
                flat = ix.reshape(-1)
                key = tuple(flat.tolist())
                if key not in keys:
                    keys[key] = len(members)
                    members.append(flat)
                which.append(keys[key])
            owner = torch.full((n,), -1, dtype=torch.long)
            offset = torch.zeros(n, dtype=torch.long)
            for g, m in enumerate(members):
                if (owner[m] >= 0).any():
                    return None
                owner[m] = g
                offset[m] = torch.arange(m.numel())
            segs: list[tuple[int, int, int]] = []  # (group or -1, start within group, length)
            for pos, (g, o) in enumerate(zip(owner.tolist(), offset.tolist())):
                if segs and segs[-1][0] == g and (g < 0 or segs[-1][1] + segs[-1][2] == o):
                    segs[-1] = (g, segs[-1][1], segs[-1][2] + 1)
                else:
                    segs.append((g, o, 1))
            return segs, which, [int(m.numel()) for m in members]

        rows = segments(self._out_idx, self.out_size)
        cols = segments(self._in_idx, self.in_size)
        if rows is None or cols is None or len(rows[0]) * len(cols[0]) > self.max_grid_pieces:
            return None  # scattered layouts (tensor products of sums): one gather is cheaper
        grid: dict[tuple[int, int], int] = {}
        for j, (r, c) in enumerate(zip(rows[1], cols[1])):
            if (r, c) in grid:
                return None
            grid[(r, c)] = j
        return {"rows": rows[0], "cols": cols[0], "grid": grid, "row_sizes": rows[2], "col_sizes": cols[2]}

    # keep bases exact across dtype changes: re-derive them from the float64 master copies
    def _apply(self, fn, recurse: bool = True):  # type: ignore[override]
        out = super()._apply(fn, recurse)
        for j, master in enumerate(self._basis64):
            cur = getattr(self, f"basis{j}")
            setattr(self, f"basis{j}", master.to(device=cur.device, dtype=cur.dtype))
        if self._sparse:
            cur = self.sparse_vals
            self.sparse_vals = self._sparse_vals64.to(device=cur.device, dtype=cur.dtype)
        if self._one_to_one:
            cur = self.one_vals
            self.one_vals = self._one_vals64.to(device=cur.device, dtype=cur.dtype)
        return out

    def bases(self) -> list[torch.Tensor]:
        """The block bases, each ``(d_out, d_in, k)``."""
        return [getattr(self, f"basis{j}") for j in range(self.num_blocks)]

    def assemble(self, coeffs: Sequence[torch.Tensor] | torch.Tensor) -> torch.Tensor:
        """Dense ``W`` (``(out, in)``; ``(out,)`` for invariants) from block coefficients: a list of
        :attr:`coeff_shapes` tensors, or all of them flattened into one ``(dim,)`` vector."""
        if isinstance(coeffs, torch.Tensor):
            flat = coeffs
            if not self._sparse and self.num_blocks:
                sizes = [a * b * k for a, b, k in self.coeff_shapes]
                coeffs = [v.view(sh) for v, sh in zip(torch.split(flat, sizes), self.coeff_shapes)]
        else:
            flat = None
        if self.num_blocks == 0:
            ref = self.basis_dtype_device()
            w = torch.zeros(self.out_size * self.in_size, dtype=ref[0], device=ref[1])
        elif self._sparse:
            if flat is not None:
                c = flat
            else:
                c = torch.cat([c.reshape(-1) for c in coeffs]) if len(coeffs) > 1 else coeffs[0].reshape(-1)
            if self._one_to_one:
                src = c if self._full else torch.cat([c, c.new_zeros(1)])
                w = src.index_select(0, self.one_cols) * self.one_vals
            else:
                vals = c.index_select(0, self.sparse_cols) * self.sparse_vals
                w = vals.new_zeros(self.out_size * self.in_size).index_add(0, self.sparse_rows, vals)
        elif self._grid is not None:
            w = self._assemble_grid(coeffs)
        else:
            vals = [(c.reshape(-1, c.shape[-1]) @ b.reshape(-1, b.shape[-1]).t()).reshape(-1)
                    for c, b in zip(coeffs, self.bases())]
            vals.append(vals[0].new_zeros(1))
            w = torch.cat(vals).index_select(0, self.gather_index)
        return w.view(self.out_size) if self.invariant else w.view(self.out_size, self.in_size)

    def assemble_many(self, flat: torch.Tensor) -> torch.Tensor:
        """:meth:`assemble` for ``k`` flat coefficient vectors ``(k, dim)`` at once: ``(k, out, in)``
        (``(k, out)`` for invariants). One gather for all ``k`` on the sparse layouts; elsewhere the
        ``k`` matrices are assembled one by one."""
        k = flat.shape[0]
        shape = (k, self.out_size) if self.invariant else (k, self.out_size, self.in_size)
        if self.num_blocks and self._sparse:
            if self._one_to_one:
                src = flat if self._full else torch.cat([flat, flat.new_zeros(k, 1)], 1)
                w = src.index_select(1, self.one_cols) * self.one_vals
            else:
                vals = flat.index_select(1, self.sparse_cols) * self.sparse_vals
                w = vals.new_zeros(k, self.out_size * self.in_size).index_add(1, self.sparse_rows, vals)
            return w.view(shape)
        return torch.stack([self.assemble(c) for c in flat]).view(shape)

    def _block_value(self, c: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
        m_out, m_in, k = c.shape
        d_out, d_in, _ = basis.shape
        v = c.reshape(m_out * m_in, k) @ basis.reshape(d_out * d_in, k).t()  # (m_out m_in, d_out d_in)
        v = v.view(m_out, m_in, d_out, d_in)
        if m_in != 1 and d_out != 1:  # (a, b, d, e) -> (a, d, b, e); a plain reshape otherwise
            v = v.permute(0, 2, 1, 3)
        return v.reshape(m_out * d_out, m_in * d_in)

    def _assemble_grid(self, coeffs: Sequence[torch.Tensor]) -> torch.Tensor:
        g = self._grid
        vals = [self._block_value(c, b) for c, b in zip(coeffs, self.bases())]
        ref = vals[0]
        bands = []
        for rg, rs, rl in g["rows"]:
            pieces = []
            for cg, cs, cl in g["cols"]:
                j = g["grid"].get((rg, cg)) if rg >= 0 and cg >= 0 else None
                if j is None:
                    pieces.append(ref.new_zeros(rl, cl))
                    continue
                v = vals[j]
                if rl != g["row_sizes"][rg]:
                    v = v[rs:rs + rl]
                if cl != g["col_sizes"][cg]:
                    v = v[:, cs:cs + cl]
                pieces.append(v)
            bands.append(pieces[0] if len(pieces) == 1 else torch.cat(pieces, 1))
        w = bands[0] if len(bands) == 1 else torch.cat(bands, 0)
        return w.reshape(-1)

    def basis_dtype_device(self) -> tuple[torch.dtype, torch.device]:
        return self._ref.dtype, self._ref.device

    def project(self, w: torch.Tensor) -> list[torch.Tensor]:
        """Coefficients of the orthogonal projection of ``w`` (``(out, in)`` or ``(out,)``)."""
        w = w.reshape(self.out_size, self.in_size)
        coeffs = []
        for oi, ii, b in zip(self._out_idx, self._in_idx, self.bases()):
            oi, ii = oi.to(w.device), ii.to(w.device)
            sub = w[oi.reshape(-1)][:, ii.reshape(-1)].reshape(oi.shape[0], oi.shape[1], ii.shape[0], ii.shape[1])
            coeffs.append(torch.einsum("adbe,dek->abk", sub, b.to(w.dtype)))
        return coeffs

    def project_flat(self, w: torch.Tensor) -> torch.Tensor:
        """:meth:`project` as one flat ``(dim,)`` vector, the layout :meth:`assemble` reads."""
        return torch.cat([c.reshape(-1) for c in self.project(w)])

    def projector(self, w: torch.Tensor) -> torch.Tensor:
        """Orthogonal projection of ``w`` onto the equivariant subspace, same shape as ``w``."""
        p = self.assemble([c.to(self.basis_dtype_device()[0]) for c in self.project(w)])
        return p.to(w.dtype).reshape(w.shape)

    def extra_repr(self) -> str:
        kind = "invariant" if self.invariant else f"in={self.in_size}"
        return f"out={self.out_size}, {kind}, blocks={self.num_blocks}, dim={self.dim}"
