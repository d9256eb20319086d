"""The cheap equivariant bilinear layer of EMLP, computed without a ``(batch, out, in)`` tensor.

emlp's ``BiLinear`` reads parts of its input as matrices: a linear map from an input component
``i`` to an output component ``o`` is a tensor of type ``o (x) i*``; wherever the input itself
contains copies ``t_1..t_n`` of that tensor type (``n = min(#copies, dim t)``), emlp fills the
``(o, i)`` blocks of a matrix ``W(x)`` with combinations of the ``t_n`` and returns ``W(x) @ x``:

    out_o[c] = sum_{n, j} theta[c, n, j] M(t_n) @ x_i[j]          (one "path" (t, i -> o))

Building ``W(x)`` costs ``batch * out * in`` numbers (~93M floats for EMLP(ch=384) at batch 500),
most of emlp's 2-5 s training step. Here ``theta`` is factorised with a per-path rank ``r``,
``theta[c, n, j] = sum_r alpha[c, n, r] beta[n, r, j]``, and computed as

    z[n, r]  = sum_j beta[n, r, j] x_i[j]        one GEMM        batch * n r m_i d_i
    P[n, r]  = M(t_n) @ z[n, r]                  elementwise     batch * n r d_o d_i
    out[c]   = sum_{n, r} alpha[c, n, r] P[n, r] one GEMM        batch * m_o n r d_o

(multiply-adds; ``m_*`` copies and ``d_*`` sizes of the components), with activations laid out
``(features, batch)`` so the per-sample products are vectorised over the batch. The only
per-sample tensors are the products, ``batch * n * r * d_o * d_i`` per path: 0.3M floats in all
for EMLP(ch=384) on O(3) at batch 500 and the default ``r = 1`` (emlp: 93M), and the layer costs
about as much as one hidden linear layer. On the CPU (float32/float64, a C compiler present) the
three steps are three autograd nodes that are their own derivatives (:mod:`rpp.nn.trilinear`), the
products of all paths one fused loop (:mod:`rpp.nn.kernels`): a Hamiltonian network's double
backward then costs ~20 autograd nodes per layer (~50 small GEMMs, 9 loops) instead of ~300 torch
ops, and the pendulum HNN training step 2.85x the same-width MLP's instead of 3.7x. Elsewhere (GPU, ``torch.compile``) the same
computation runs as plain torch ops. ``rank=None`` takes ``r = min(m_i, m_o)``, which spans
exactly emlp's family of maps (about 3x the cost of ``r = 1`` at ch=384). Measured on the inertia
task (O(3), 200 examples, 600 Adam steps, standardised target): at ch=384 ranks 1 and 2 reach test
MSE 0.015 and 0.014; at ch=128 ranks 1, 2, 4 and full reach 0.17-0.25, and no bilinear layer 0.38-0.50.

``M(t)`` reads a tensor ``t`` whose factors are a rearrangement of those of ``o (x) i*`` as a
``(d_o, d_i)`` matrix by a fixed axis permutation; every path is checked numerically against
``rho`` of sampled group elements when the layer is built and dropped (with a warning) if it is not
equivariant. The copies ``t_1..t_n`` are the first ``n`` of their type (deterministic, so a saved
model reloads identically; emlp chose them at random). Scalars are not used as ``t`` (as emlp).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from . import kernels, trilinear
from .linear import _frozen, frozen_active
from .priors import PriorGroups, PriorLayer

__all__ = ["BiLinear"]


@dataclass
class _Path:
    t: Any
    i: Any
    o: Any
    n: int
    m_i: int
    m_o: int
    d_i: int
    d_o: int
    r: int


def _runs(ix: torch.Tensor, max_runs: int | None = 8) -> list[tuple[int, int]] | None:
    """``ix`` as runs ``(start, length)`` of consecutive positions; None if more than ``max_runs``."""
    runs: list[tuple[int, int]] = []
    for v in ix.tolist():
        if runs and runs[-1][0] + runs[-1][1] == v:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((v, 1))
            if max_runs is not None and len(runs) > max_runs:
                return None
    return runs


def _range(ix: torch.Tensor) -> tuple[int, int] | None:
    """``(start, length)`` if ``ix`` is consecutive positions, else None."""
    a = int(ix[0]) if ix.numel() else 0
    return (a, int(ix.numel())) if torch.equal(ix, torch.arange(a, a + ix.numel())) else None


def _views(flat: torch.Tensor, shapes: list[tuple[int, int]]) -> list[torch.Tensor]:
    if not shapes:
        return []
    if len(shapes) == 1:
        return [flat.view(shapes[0])]
    return [v.view(sh) for v, sh in zip(torch.split(flat, [a * b for a, b in shapes]), shapes)]


class BiLinear(PriorLayer, nn.Module):
    r"""Equivariant bilinear layer ``x -> W(x) x`` with ``W(x)`` built from matrix-shaped parts of ``x``.

    Args:
        rep_in: input representation.
        rep_out: output representation.
        group: the symmetry group (used to check each contraction path when building).
        rank: rank ``r`` of each path's coefficients (capped at ``min(m_i, m_o)``); ``None``: full.
        max_copies: cap on ``n``, the copies of each tensor type read as matrices (``None``:
            emlp's ``min(#copies, dim)``).
        init_scale: the effective coefficients ``theta`` start with variance ``init_scale^2 / fan``
            (``fan``: the number of products summed into an output), so unit-variance inputs
            give outputs of standard deviation about ``init_scale``.
        prior_var: variance of a Gaussian prior on the layer's parameters (``None``: flat, the
            default; the original RPP pendulum runner decayed them with the equivariant weights).

    Shape:
        - Input: ``(*, rep_in.size())``
        - Output: ``(*, rep_out.size())``

    Examples::

        >>> rep = gated(uniform_rep(64, O(3)))                   # doctest: +SKIP
        >>> bl = BiLinear(rep, rep, O(3))
        >>> y = bl(torch.randn(10, rep.size()))
    """

    def __init__(self, rep_in: Any, rep_out: Any, group: Any = None, rank: int | None = 1,
                 max_copies: int | None = None, init_scale: float = 0.3, prior_var: float | None = None,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        self.prior_var = prior_var
        factory = {"device": device, "dtype": dtype or torch.get_default_dtype()}
        self.in_features, self.out_features = int(rep_in.size()), int(rep_out.size())
        self.init_scale, self.rank, self.max_copies = init_scale, rank, max_copies
        group = group if group is not None else getattr(rep_in, "G", None)

        in_types = self._group_components(rep_in)
        out_types = self._group_components(rep_out)
        gs = None if group is None else torch.as_tensor(group.samples(2, generator=0), dtype=torch.float64)

        paths: list[_Path] = []
        self._path_index: list[tuple[torch.Tensor, torch.Tensor]] = []
        rejected = 0
        for o, o_idx in out_types.items():
            for i, i_idx in in_types.items():
                for t, t_idx in in_types.items():
                    perm = self._contraction(t, i, o)
                    if perm is None:
                        continue
                    if gs is None or not self._check(t, i, o, perm, gs):
                        rejected += 1
                        continue
                    m_t, d_t = t_idx.shape
                    n = min(m_t, d_t) if max_copies is None else max(1, min(m_t, d_t, int(max_copies)))
                    sel = torch.arange(n)  # the first n copies (deterministic; contiguous for sums of copies)
                    t_flat = t_idx[sel][:, perm].reshape(-1)  # (n * d_o * d_i) positions of M(t_n)
                    m_i, d_i = i_idx.shape
                    m_o, d_o = o_idx.shape
                    r = min(m_i, m_o) if rank is None else max(1, min(int(rank), m_i, m_o))
                    paths.append(_Path(t, i, o, n, m_i, m_o, d_i, d_o, r))
                    self._path_index.append((t_flat, i_idx.reshape(-1)))
        if rejected:
            warnings.warn(f"BiLinear: {rejected} contraction path(s) failed the equivariance check "
                          "(or no group was given) and were dropped", stacklevel=2)
        self.paths = paths

        # Parameters are merged per input type (beta: all paths reading that x_i, one GEMM) and per
        # output type (alpha: all paths writing that o, one GEMM); path j owns a slice of each.
        self._in_types = [i for i in in_types if any(p.i == i for p in paths)]
        self._out_types = [o for o in out_types if any(p.o == o for p in paths)]
        self._path_in = [self._in_types.index(p.i) for p in paths]
        self._path_out = [self._out_types.index(p.o) for p in paths]
        self._in_rows: list[list[int]] = [[] for _ in self._in_types]   # n r per path, per input type
        self._out_cols: list[list[int]] = [[] for _ in self._out_types]  # n r per path, per output type
        self._in_paths: list[list[int]] = [[] for _ in self._in_types]
        self._out_paths: list[list[int]] = [[] for _ in self._out_types]
        for j, p in enumerate(paths):
            self._in_rows[self._path_in[j]].append(p.n * p.r)
            self._in_paths[self._path_in[j]].append(j)
            self._out_cols[self._path_out[j]].append(p.n * p.r)
            self._out_paths[self._path_out[j]].append(j)
        # one flat parameter each for all betas and all alphas (few tensors: each costs autograd and
        # optimizer time per step); :attr:`in_weights` / :attr:`out_weights` are views of them
        self._in_shapes = [(sum(rows), int(in_types[i].shape[0])) for i, rows in zip(self._in_types, self._in_rows)]
        self._out_shapes = [(int(out_types[o].shape[0]), sum(cols)) for o, cols in zip(self._out_types, self._out_cols)]
        self.weight_in = nn.Parameter(torch.empty(sum(a * b for a, b in self._in_shapes), **factory))
        self.weight_out = nn.Parameter(torch.empty(sum(a * b for a, b in self._out_shapes), **factory))
        self._in_dims = [tuple(in_types[i].shape) for i in self._in_types]   # (m_i, d_i)

        # Operands: each x_i once, then each M(t_n). Rows that are runs of consecutive positions are
        # read as views of one split of the input (no gather); others with one gather.
        operands = [in_types[i].reshape(-1) for i in self._in_types] + [t for t, _ in self._path_index]
        self._operand_runs: list[list[tuple[int, int]] | None] = [_runs(ix) for ix in operands]
        cuts = {0, self.in_features}
        for runs in self._operand_runs:
            for a, n in runs or []:
                cuts.update((a, a + n))
        cuts_sorted = sorted(cuts)
        self._chunk_sizes = [b_ - a_ for a_, b_ in zip(cuts_sorted, cuts_sorted[1:])]
        chunk_of = {a_: k for k, a_ in enumerate(cuts_sorted[:-1])}
        self._operand_chunks: list[list[int] | None] = []
        gathered = []
        for ix, runs in zip(operands, self._operand_runs):
            if runs is None:
                self._operand_chunks.append(None)
                gathered.append(ix)
                continue
            ids = []
            for a_, n_ in runs:
                k = chunk_of[a_]
                while n_ > 0:
                    ids.append(k)
                    n_ -= self._chunk_sizes[k]
                    k += 1
            self._operand_chunks.append(ids)
        self._gather_sizes = [int(ix.numel()) for ix in gathered]
        self.register_buffer("in_index", torch.cat(gathered) if gathered else torch.zeros(0, dtype=torch.long),
                             persistent=False)

        self._build_fused(in_types, out_types)

        # Outputs: one block per output type reached by a path; placed by slicing the blocks into runs
        # of consecutive positions and concatenating in position order (one copy), zeros elsewhere.
        pieces: list[tuple[int, int, int, int]] = []  # (position, length, output type or -1, row offset)
        covered = torch.zeros(self.out_features, dtype=torch.bool)
        for k, o in enumerate(self._out_types):
            pos = out_types[o].reshape(-1)
            covered[pos] = True
            runs = _runs(pos, max_runs=None)
            off = 0
            for a_, n_ in runs:
                pieces.append((a_, n_, k, off))
                off += n_
        for a_, n_ in _runs(torch.nonzero(~covered).reshape(-1), max_runs=None) or []:
            pieces.append((a_, n_, -1, 0))
        pieces.sort()
        self._out_pieces = [(n_, k, off) for _, n_, k, off in pieces]
        self.reset_parameters()

    def _build_fused(self, in_types: dict[Any, torch.Tensor], out_types: dict[Any, torch.Tensor]) -> None:
        """Metadata of the fast path (three rpp.nn.trilinear nodes around the rpp.nn.kernels loops):
        z rows grouped by input type, product rows by output type, and where each path's M(t_n)
        entries live in the input."""
        z_base, off = [], 0
        for (m_i, d_i), rows in zip(self._in_dims, self._in_rows):
            z_base.append(off)
            off += sum(rows) * d_i
        self._z_rows = off
        self._out_dims = [tuple(out_types[o].shape) for o in self._out_types]  # (m_o, d_o)
        p_base, off = [], 0
        for (m_o, d_o), cols in zip(self._out_dims, self._out_cols):
            p_base.append(off)
            off += sum(cols) * d_o
        self._p_rows = off
        meta_rows, t_off = [], 0
        for j, p in enumerate(self.paths):
            q, k = self._path_in[j], self._path_out[j]
            zr = z_base[q] + sum(self._in_rows[q][:self._in_paths[q].index(j)]) * p.d_i
            pr = p_base[k] + sum(self._out_cols[k][:self._out_paths[k].index(j)]) * p.d_o
            meta_rows.append([p.n, p.r, p.d_o, p.d_i, t_off, zr, pr])
            t_off += p.n * p.d_o * p.d_i
        self._z_base, self._p_base = z_base, p_base
        self.register_buffer("path_meta", torch.tensor(meta_rows, dtype=torch.long).reshape(-1, 7), persistent=False)
        self.register_buffer("t_pos", torch.cat([t for t, _ in self._path_index]) if self.paths else
                             torch.zeros(0, dtype=torch.long), persistent=False)
        self._in_ranges = [_range(in_types[i].reshape(-1)) for i in self._in_types]
        self._out_ranges = [_range(out_types[o].reshape(-1)) for o in self._out_types]
        # the fused path needs every input and output type in consecutive positions (EMLP's layouts)
        self._z_form = self._p_form = self._y_form = None
        if self.paths and all(r is not None for r in self._in_ranges + self._out_ranges):
            offs_in = [0]
            for a_, b_ in self._in_shapes:
                offs_in.append(offs_in[-1] + a_ * b_)
            offs_out = [0]
            for a_, b_ in self._out_shapes:
                offs_out.append(offs_out[-1] + a_ * b_)
            self._z_form = trilinear.BlockMatmul(
                [(offs_in[q], nr, m_i, d_i, self._in_ranges[q][0], self._z_base[q])
                 for q, ((nr, m_i), (_, d_i)) in enumerate(zip(self._in_shapes, self._in_dims))],
                self.in_features, self._z_rows)
            self._p_form = _Products(self)
            self._y_form = trilinear.BlockMatmul(
                [(offs_out[k], m_o, nr, d_o, self._p_base[k], self._out_ranges[k][0])
                 for k, ((m_o, nr), (_, d_o)) in enumerate(zip(self._out_shapes, self._out_dims))],
                self._p_rows, self.out_features)

    @property
    def in_weights(self) -> list[torch.Tensor]:
        """``beta`` per input type: ``(sum of n r over its paths, m_i)`` views of :attr:`weight_in`."""
        return _views(self.weight_in, self._in_shapes)

    @property
    def out_weights(self) -> list[torch.Tensor]:
        """``alpha`` per output type: ``(m_o, sum of n r over its paths)`` views of :attr:`weight_out`."""
        return _views(self.weight_out, self._out_shapes)

    def _slices(self, j: int) -> tuple[slice, slice]:
        """Rows of path ``j`` in its input type's ``in_weights``, columns in its output type's ``out_weights``."""
        qi, qo = self._path_in[j], self._path_out[j]
        ri, ro = self._in_paths[qi].index(j), self._out_paths[qo].index(j)
        a, b = sum(self._in_rows[qi][:ri]), sum(self._out_cols[qo][:ro])
        return slice(a, a + self._in_rows[qi][ri]), slice(b, b + self._out_cols[qo][ro])

    @staticmethod
    def _group_components(rep: Any) -> dict[Any, torch.Tensor]:
        """atom -> LongTensor (copies, size) of its coordinates, in order of first appearance."""
        out: dict[Any, list[torch.Tensor]] = {}
        for atom, idx in rep.component_indices():
            out.setdefault(atom, []).append(torch.as_tensor(idx, dtype=torch.long))
        return {k: torch.stack(v) for k, v in out.items()}

    @staticmethod
    def _contraction(t: Any, i: Any, o: Any) -> list[int] | None:
        """Flat permutation reading ``t`` as a ``(d_o, d_i)`` matrix of type ``o (x) i*``, or None.

        ``t`` qualifies when its tensor factors are a rearrangement of those of ``o (x) i*`` (same
        primitives V / V* on the same coordinate blocks, same pseudoscalar factors).
        """
        if t.is_scalar:
            return None
        w = (o * i.dual()).atoms()[0]
        if tuple(w.pseudo) != tuple(t.pseudo):
            return None
        wp, tp = list(w.tensor_prims), list(t.tensor_prims)
        if sorted(wp) != sorted(tp):
            return None
        used = [False] * len(tp)
        axes = []
        for p in wp:  # W's axes in row-major (o factors, then i* factors) order
            k = next(k for k in range(len(tp)) if not used[k] and tp[k] == p)
            used[k] = True
            axes.append(k)
        d_t = int(t.size())
        flat = np.arange(d_t).reshape(tuple(t.dims)).transpose(axes).reshape(-1)
        return flat.tolist()

    @staticmethod
    def _check(t: Any, i: Any, o: Any, perm: list[int], gs: torch.Tensor) -> bool:
        gen = torch.Generator().manual_seed(0)
        d_o, d_i = int(o.size()), int(i.size())
        xt = torch.randn(int(t.size()), generator=gen, dtype=torch.float64)
        for g in gs:
            rt, ri, ro = (torch.as_tensor(rep.rho(g), dtype=torch.float64) for rep in (t, i, o))
            lhs = (rt @ xt)[perm].reshape(d_o, d_i)
            rhs = ro @ xt[perm].reshape(d_o, d_i) @ torch.linalg.inv(ri)
            if not torch.allclose(lhs, rhs, atol=1e-8 * max(1.0, float(rhs.abs().max()))):
                return False
        return True

    def reset_parameters(self) -> None:
        with torch.no_grad():
            ins, outs = self.in_weights, self.out_weights
            fan = [0] * len(self._out_types)
            for p, k in zip(self.paths, self._path_out):
                fan[k] += p.n * p.m_i * p.d_i
            for j, p in enumerate(self.paths):
                rows, cols = self._slices(j)
                # theta = sum_r alpha beta has variance r var(alpha) var(beta) = init_scale^2 / fan:
                # an output fed by unit-variance inputs starts with variance ~ init_scale^2
                ins[self._path_in[j]][rows].normal_(0.0, 1.0 / math.sqrt(p.m_i))
                outs[self._path_out[j]][:, cols].normal_(
                    0.0, self.init_scale * math.sqrt(p.m_i / (p.r * fan[self._path_out[j]])))

    def coefficients(self, j: int) -> torch.Tensor:
        """The effective ``theta[c, n, j]`` ``(m_o, n, m_i)`` of path ``j``."""
        p = self.paths[j]
        rows, cols = self._slices(j)
        alpha = self.out_weights[self._path_out[j]][:, cols].reshape(p.m_o, p.n, p.r)
        beta = self.in_weights[self._path_in[j]][rows].reshape(p.n, p.r, p.m_i)
        return torch.einsum("cnr,nrj->cnj", alpha, beta)

    def _operands(self, xt: torch.Tensor) -> list[torch.Tensor]:
        chunks = torch.split(xt, self._chunk_sizes)
        gathered = iter(torch.split(xt.index_select(0, self.in_index), self._gather_sizes)
                        if self._gather_sizes else ())
        out = []
        for ids in self._operand_chunks:
            if ids is None:
                out.append(next(gathered))
            else:
                out.append(chunks[ids[0]] if len(ids) == 1 else torch.cat([chunks[k] for k in ids], 0))
        return out


    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        y = self.forward_t(x.reshape(-1, x.shape[-1]).t().contiguous())
        return y.t().reshape(*lead, self.out_features)

    def forward_t(self, xt: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` on features-first activations: ``(in_features, batch) -> (out_features, batch)``
        (what :class:`~rpp.nn.EMLP` uses inside: no activation is transposed)."""
        if not self.paths:
            return xt.new_zeros(self.out_features, xt.shape[1])
        if self._y_form is not None and not torch.compiler.is_compiling() and kernels.available(xt):
            return self._forward_fused(xt)
        return self._forward_autograd(xt)

    def _forward_fused(self, xt: torch.Tensor) -> torch.Tensor:
        """Three autograd nodes (rpp.nn.trilinear): per-type GEMMs in, the fused per-path products
        (rpp.nn.kernels), per-type GEMMs out."""
        if not torch.is_grad_enabled() and frozen_active():  # weights fixed for many calls: dense GEMM stages
            return _frozen(self, "plan", (self.weight_in, self.weight_out), self.frozen_forward_t)(xt.contiguous())
        return self._fused(self.weight_in, self.weight_out, xt)

    def _fused(self, w_in: torch.Tensor, w_out: torch.Tensor, xt: torch.Tensor) -> torch.Tensor:
        """The fused path with the given weights: this layer's, or ``k`` layers' stacked (``(k, numel)``
        weights, ``(k, in, batch)`` activations; rpp.nn.stacked)."""
        if not torch.is_grad_enabled():  # acting and evaluation: the same three maps, no autograd nodes
            xt = xt.contiguous()
            z = self._z_form.compute("out", w_in, xt, None)
            return self._y_form.compute("out", w_out, self._p_form.compute("out", xt, z, None), None)
        z = trilinear.apply(self._z_form, w_in, xt)
        prods = trilinear.apply(self._p_form, xt, z)
        return trilinear.apply(self._y_form, w_out, prods)

    def frozen_forward_t(self, residual: bool = False) -> Callable[[torch.Tensor], torch.Tensor]:
        """:meth:`forward_t` (plus its input when ``residual``, as an EMLP block adds it) with this
        moment's weights bound in: the two GEMM stages as dense matrices around the fused products."""
        if not self.paths:
            return (lambda xt: xt) if residual else (lambda xt: xt.new_zeros(self.out_features, xt.shape[1]))
        if self._y_form is None or not kernels.available(self.weight_in):
            def plain(xt: torch.Tensor) -> torch.Tensor:
                y = self._forward_autograd(xt)
                return xt + y if residual else y

            return plain
        with torch.no_grad():
            mz = self._z_form.dense(self.weight_in).detach()
            my = self._y_form.dense(self.weight_out).detach()
        meta, t_pos, rows = self.path_meta, self.t_pos, self._p_rows

        def fused(xt: torch.Tensor) -> torch.Tensor:
            xt = xt.contiguous()
            prods = kernels.products(xt, meta, t_pos, (mz @ xt).contiguous(), rows)
            return torch.addmm(xt, my, prods) if residual else my @ prods

        return fused

    def _forward_autograd(self, xt: torch.Tensor, xt_in: torch.Tensor | None = None) -> torch.Tensor:
        """The forward as plain differentiable torch ops (GPU, torch.compile, no C compiler); with
        ``xt_in``, ``W(xt) @ xt_in`` (the matrices read from ``xt``, the vectors from ``xt_in``)."""
        b = xt.shape[1]
        ops = self._operands(xt)
        nq = len(self._in_types)
        if xt_in is not None:
            ops = self._operands(xt_in)[:nq] + ops[nq:]
        z: list[torch.Tensor] = [xt] * len(self.paths)
        for q, (w, (m_i, d_i)) in enumerate(zip(self.in_weights, self._in_dims)):
            zq = w @ ops[q].reshape(m_i, d_i * b)  # every path reading x_i at once: (sum n r, d_i b)
            for j, zj in zip(self._in_paths[q], torch.split(zq, self._in_rows[q])):
                z[j] = zj
        prods: list[torch.Tensor] = []
        for j, p in enumerate(self.paths):
            mat = ops[nq + j]  # M(t_n): (n, d_o, d_i, b)
            if p.d_i == 1:
                prod = mat.reshape(p.n, 1, p.d_o, b) * z[j].view(p.n, p.r, 1, b)
            else:
                prod = (mat.reshape(p.n, 1, p.d_o, p.d_i, b) * z[j].view(p.n, p.r, 1, p.d_i, b)).sum(3)
            prods.append(prod.reshape(p.n * p.r, p.d_o * b))
        outs = []
        for k, a in enumerate(self.out_weights):
            ps = [prods[j] for j in self._out_paths[k]]
            outs.append((a @ (ps[0] if len(ps) == 1 else torch.cat(ps, 0))).view(-1, b))  # (m_o d_o, b)
        parts = [xt.new_zeros(n_, b) if k < 0 else
                 (outs[k] if n_ == outs[k].shape[0] else outs[k][off:off + n_]) for n_, k, off in self._out_pieces]
        return parts[0] if len(parts) == 1 else torch.cat(parts, 0)

    def weight_matrix(self, x: torch.Tensor) -> torch.Tensor:
        """The matrices ``W(x)`` (*, out_features, in_features) with ``self(x) == W(x) @ x``: the layer as
        emlp's ``bilinear_weights`` exposes it (a view for inspection; the forward never builds it).

        Examples::

            >>> W = bl.weight_matrix(x)                                           # doctest: +SKIP
            >>> torch.allclose(bl(x), (W @ x[..., None])[..., 0])
            True
        """
        lead = x.shape[:-1]
        xb = x.reshape(-1, self.in_features)
        b, n = xb.shape[0], self.in_features
        if not self.paths:
            return xb.new_zeros(*lead, self.out_features, n)
        xt = xb.repeat_interleave(n, 0).t().contiguous()             # (in, b n): sample s in columns s n..
        eye = torch.eye(n, dtype=xb.dtype, device=xb.device).repeat(b, 1).t().contiguous()  # unit vectors
        w = self._forward_autograd(xt, eye)                           # (out, b n)
        return w.reshape(self.out_features, b, n).permute(1, 0, 2).reshape(*lead, self.out_features, n)

    def own_prior_groups(self, include_bias: bool = True) -> PriorGroups:
        """This module's parameters under a prior, as ``(variance, tensors)`` groups."""
        return [(self.prior_var, list(self.parameters()))]

    def extra_repr(self) -> str:
        return (f"in_features={self.in_features}, out_features={self.out_features}, "
                f"paths={len(self.paths)}, rank={self.rank}, "
                f"params={self.weight_in.numel() + self.weight_out.numel()}")


class _Products:
    """The per-path products as a bilinear map of ``(x, z)`` (slots for rpp.nn.trilinear):
    ``"out"``: P from x and z, ``"a"``: the gradient in x from z and dP, ``"b"``: in z from x and dP."""

    def __init__(self, layer: BiLinear) -> None:
        self.layer = layer

    def compute(self, slot: str, x: Any, z: Any, g: Any) -> torch.Tensor:
        bl = self.layer
        if slot == "out":
            return kernels.products(x, bl.path_meta, bl.t_pos, z, bl._p_rows)
        if slot == "b":
            return kernels.products_adjoint_z(x, bl.path_meta, bl.t_pos, g, bl._z_rows)
        return kernels.products_adjoint_t(g, z, bl.path_meta, bl.t_pos, bl.in_features)
