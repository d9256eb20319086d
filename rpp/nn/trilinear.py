"""Bilinear maps differentiated by hand, to every order, as one autograd node each.

A bilinear map ``out = F(a, b)`` defines the trilinear form ``Psi(a, b, g) = <g, F(a, b)>``. Its
three gradients are ``F(a, b)`` itself (slot ``"out"``), ``dF/da^T g`` (slot ``"a"``, from ``b`` and
``g``) and ``dF/db^T g`` (slot ``"b"``, from ``a`` and ``g``). Because ``Psi`` is linear in each
argument, the derivative of any slot's value with respect to another argument, applied to an
incoming gradient, is that argument's slot computed with the incoming gradient in place of the
first slot's argument. So one :class:`torch.autograd.Function` that computes "a slot from the
other two" is its own backward, and double (or higher) backward works with no extra code.

This matters for Hamiltonian networks, whose training step differentiates the network twice:
:class:`rpp.nn.BiLinear` is three such maps (per-type GEMMs in, fused per-path products, per-type
GEMMs out), three autograd nodes instead of ~50 ops whose second derivative autograd would
otherwise build op by op (each slice, concatenation and broadcast adding zero-filled buffers).

A *form* is any object with ``compute(slot, a, b, g) -> Tensor`` (``None`` in the slot's own
place; every tensor contiguous).
"""

from __future__ import annotations

from typing import Any, Protocol

import torch

from . import kernels

__all__ = ["BilinearForm", "BlockMatmul", "apply"]


class BilinearForm(Protocol):
    def compute(self, slot: str, a: torch.Tensor | None, b: torch.Tensor | None,
                g: torch.Tensor | None) -> torch.Tensor: ...


def apply(form: BilinearForm, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``F(a, b)`` as one autograd node that is differentiable to every order."""
    return _Trilinear.apply(form, "out", a, b, None)


def _will_execute(t: torch.Tensor | None, form: Any, slot: int) -> bool:
    """Whether the running backward needs a gradient for ``t`` (True when that cannot be told).

    Only asked for leaves (parameters): the gradient of an intermediate tensor is needed whenever it
    requires one, in practice; a parameter's is not when the backward has ``inputs`` (the input
    gradient of a Hamiltonian network is ``autograd.grad(H, z)``). A leaf's gradient node is found
    through a view, which costs more than the rest of a backward here, so the form keeps the node of
    the last leaf seen in each slot (one per slot and form). A cached node can only be stale (after
    ``.double()``, say, the leaf gets a new one), which would read as "not needed": so "not needed"
    is always confirmed with a fresh lookup, and only "needed" is answered from the cache."""
    if t is None or not t.requires_grad:
        return False
    if t.grad_fn is not None:
        return True
    try:
        cache = form.__dict__.setdefault("_accumulate_grad", {})
        node = cache.get(slot)
        if node is not None and node.variable is t and torch._C._will_engine_execute_node(node):
            return True
        node = cache[slot] = torch.autograd.graph.get_gradient_edge(t).node
        return bool(torch._C._will_engine_execute_node(node))
    except Exception:  # noqa: BLE001 - private API; computing a gradient nobody reads is only slower
        return True


_SLOTS = ("a", "b", "out")


class _Trilinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, form: BilinearForm, slot: str, a: Any, b: Any, g: Any) -> torch.Tensor:  # type: ignore[override]
        if a is not None:
            a = a.contiguous()
        if b is not None:
            b = b.contiguous()
        if g is not None:
            g = g.contiguous()
        ctx.form, ctx.slot = form, slot
        ctx.save_for_backward(a, b, g)
        return form.compute(slot, a, b, g)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> Any:  # type: ignore[override]
        vals = list(ctx.saved_tensors)
        mine = _SLOTS.index(ctx.slot)
        vals[mine] = grad
        need = ctx.needs_input_grad
        out: list[Any] = [None, None, None, None, None]
        for i in range(3):
            if i == mine or not need[i + 2] or not _will_execute(vals[i], ctx.form, i):
                continue
            args = list(vals)
            args[i] = None
            out[i + 2] = _Trilinear.apply(ctx.form, _SLOTS[i], *args)
        return tuple(out)


class BlockMatmul:
    """``Y[rows_k] = W_k @ X[cols_k]`` for a few blocks: ``a`` is the flat parameter holding every
    ``W_k`` (``(p_k, q_k)`` at ``offset_k``), ``b`` the features-first input ``(in_size, batch)``.

    Block ``k`` reads input rows ``[s_k, s_k + q_k d_k)`` as a ``(q_k, d_k batch)`` matrix and writes
    output rows ``[t_k, t_k + p_k d_k)`` as ``(p_k, d_k batch)``: the layout of ``m`` copies of a
    ``d``-dimensional representation with the batch innermost. Input ranges must not overlap, nor
    output ranges; rows no block writes are zero. With a leading dimension on every operand (``a``
    ``(k, numel)``, activations ``(k, rows, batch)``) it is ``k`` such maps, each with its own weights.

    Args:
        blocks: ``(offset, p, q, d, in_start, out_start)`` per block.
        in_size, out_size: rows of the input and the output.
    """

    def __init__(self, blocks: list[tuple[int, int, int, int, int, int]], in_size: int, out_size: int) -> None:
        self.blocks = [b for b in blocks if b[1] * b[2] > 0]
        self.in_size, self.out_size = in_size, out_size
        self.numel = sum(p * q for _, p, q, _, _, _ in self.blocks)
        w_spans = sorted((o, p * q) for o, p, q, _, _, _ in self.blocks)
        if [o for o, _ in w_spans] != [sum(n for _, n in w_spans[:k]) for k in range(len(w_spans))]:
            raise ValueError("BlockMatmul weights must tile the flat parameter")
        ins = sorted((s, q * d) for _, _, q, d, s, _ in self.blocks)
        outs = sorted((t, p * d) for _, p, _, d, _, t in self.blocks)
        for spans, size in ((ins, in_size), (outs, out_size)):
            if any(a0 + n0 > a1 for (a0, n0), (a1, _) in zip(spans, spans[1:])) or \
                    any(a + n > size for a, n in spans):
                raise ValueError("BlockMatmul blocks overlap or run past the tensor")
        self.in_covered = sum(n for _, n in ins) == in_size
        self.out_covered = sum(n for _, n in outs) == out_size
        self._dense_index: dict[torch.device, torch.Tensor] = {}
        self._narrow = [b for b in self.blocks if min(b[1], b[2]) <= 8]  # the C kernel's
        self._wide = [b for b in self.blocks if min(b[1], b[2]) > 8]
        self._tables: dict[torch.device, torch.Tensor] = {}

    def dense(self, w: torch.Tensor) -> torch.Tensor:
        """The map as one ``(out_size, in_size)`` matrix: block ``k`` is ``W_k (x) I_d``. For many calls
        with the same weights (acting, evaluation), where the per-block views would cost more than
        the arithmetic."""
        index = self._dense_index.get(w.device)
        if index is None:
            index = self._dense_index[w.device] = self._dense_gather().to(w.device)
        return torch.cat([w.reshape(-1), w.new_zeros(1)]).index_select(0, index).view(self.out_size, self.in_size)

    def _dense_gather(self) -> torch.Tensor:
        """For each entry of :meth:`dense`'s matrix, the index of its weight in the flat parameter, or
        ``numel`` (a zero) off the blocks' diagonals: ``(W_k (x) I_d)[i d + a, j d + b] = W_k[i, j] [a = b]``."""
        index = torch.full((self.out_size, self.in_size), self.numel, dtype=torch.long)
        for off, p, q, d, s, t in self.blocks:
            w_idx = off + torch.arange(p * q).view(p, 1, q, 1)
            eye = torch.eye(d, dtype=torch.bool).view(1, d, 1, d)
            index[t:t + p * d, s:s + q * d] = torch.where(eye, w_idx, self.numel).reshape(p * d, q * d)
        return index.reshape(-1)

    def compute(self, slot: str, w: Any, x: Any, g: Any) -> torch.Tensor:
        ref = x if x is not None else g
        lead, cols = ref.shape[:-2], ref.shape[-1]
        if slot == "out":
            out = (ref.new_empty if self.out_covered else ref.new_zeros)(*lead, self.out_size, cols)
        elif slot == "a":
            out = ref.new_empty(*lead, self.numel)
        else:
            out = (ref.new_empty if self.in_covered else ref.new_zeros)(*lead, self.in_size, cols)
        blocks = self.blocks
        if self._narrow and kernels.available(ref):
            # blocks with a side of at most 8 in one C call (rpp.nn.kernels.block_matmul); the wider
            # ones, where torch's GEMMs are faster (measured: 0.73-0.9x in C), below
            table = self._tables.get(ref.device)
            if table is None:
                table = self._tables[ref.device] = torch.tensor(self._narrow, dtype=torch.long).reshape(-1, 6)
            a, b = {"out": (w, x), "b": (w, g), "a": (g, x)}[slot]
            kernels.block_matmul(slot, table, a, b, out)
            blocks = self._wide
        if blocks:
            (self._loops_many if ref.dim() == 3 else self._loops)(slot, w, x, g, out, blocks)
        return out

    @staticmethod
    def _loops(slot: str, w: Any, x: Any, g: Any, out: torch.Tensor, blocks: list) -> None:
        # Blocks are read and written as strided views of the (contiguous) operands: one call per
        # view, which is most of this function's cost at these sizes (as_strided offsets are absolute)
        cols = out.shape[-1] if slot != "a" else x.shape[1]
        o0 = out.storage_offset()
        if slot == "out":
            w0, x0 = w.storage_offset(), x.storage_offset()
            for off, p, q, d, s, t in blocks:
                n = d * cols
                torch.mm(w.as_strided((p, q), (q, 1), w0 + off), x.as_strided((q, n), (n, 1), x0 + s * cols),
                         out=out.as_strided((p, n), (n, 1), o0 + t * cols))
        elif slot == "a":  # dPsi/dW = G X^T per block
            g0, x0 = g.storage_offset(), x.storage_offset()
            for off, p, q, d, s, t in blocks:
                n = d * cols
                torch.mm(g.as_strided((p, n), (n, 1), g0 + t * cols), x.as_strided((n, q), (1, n), x0 + s * cols),
                         out=out.as_strided((p, q), (q, 1), o0 + off))
        else:
            w0, g0 = w.storage_offset(), g.storage_offset()
            for off, p, q, d, s, t in blocks:
                n = d * cols
                torch.mm(w.as_strided((q, p), (1, q), w0 + off), g.as_strided((p, n), (n, 1), g0 + t * cols),
                         out=out.as_strided((q, n), (n, 1), o0 + s * cols))

    @staticmethod
    def _loops_many(slot: str, w: Any, x: Any, g: Any, out: torch.Tensor, blocks: list) -> None:
        """:meth:`_loops` for ``k`` maps at once: ``w`` ``(k, numel)``, activations ``(k, rows, batch)``;
        one batched product per block for all ``k``. (Not also the one-map case: as k = 1 through here,
        with its extra views, a training step measured 1-2% slower on inertia and 4-6% on the pendulum
        HNN, whose double backward calls this most.)"""
        ref = x if x is not None else g
        k, cols = ref.shape[0], ref.shape[2]
        o0, os_ = out.storage_offset(), out.stride(0)
        if slot == "out":
            w0, x0, ws, xs = w.storage_offset(), x.storage_offset(), w.stride(0), x.stride(0)
            for off, p, q, d, s, t in blocks:
                n = d * cols
                torch.bmm(w.as_strided((k, p, q), (ws, q, 1), w0 + off),
                          x.as_strided((k, q, n), (xs, n, 1), x0 + s * cols),
                          out=out.as_strided((k, p, n), (os_, n, 1), o0 + t * cols))
        elif slot == "a":
            g0, x0, gs, xs = g.storage_offset(), x.storage_offset(), g.stride(0), x.stride(0)
            for off, p, q, d, s, t in blocks:
                n = d * cols
                torch.bmm(g.as_strided((k, p, n), (gs, n, 1), g0 + t * cols),
                          x.as_strided((k, n, q), (xs, 1, n), x0 + s * cols),
                          out=out.as_strided((k, p, q), (os_, q, 1), o0 + off))
        else:
            w0, g0, ws, gs = w.storage_offset(), g.storage_offset(), w.stride(0), g.stride(0)
            for off, p, q, d, s, t in blocks:
                n = d * cols
                torch.bmm(w.as_strided((k, q, p), (ws, 1, q), w0 + off),
                          g.as_strided((k, p, n), (gs, n, 1), g0 + t * cols),
                          out=out.as_strided((k, q, n), (os_, n, 1), o0 + s * cols))
