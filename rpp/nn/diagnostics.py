"""How equivariant is a model? Output equivariance error and per-layer off-subspace weight."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator, Mapping

import torch
from torch import nn

from ..reps.equivariance import _rms, equivariance_error, scale_adjusted_equivariance_error
from .basis import HomBasis, bind_rep
from .gated import RPPGatedNonlinearity
from .linear import EquivariantLinear, RPPLinear

__all__ = ["equivariance_error", "scale_adjusted_equivariance_error", "off_equivariant_fraction", "layer_report",
           "free_fractions", "free_share", "zeroed"]


@contextmanager
def zeroed(params: Iterable[torch.Tensor]) -> Iterator[None]:
    """Parameters set to 0 inside the block and restored bit for bit after it (also on an error): to
    measure what a part of a model contributes, e.g. ``with zeroed(head_free_params): err = ...``.

    Examples::

        >>> lin = torch.nn.Linear(3, 2)
        >>> w = lin.weight.detach().clone()
        >>> with zeroed([lin.bias]):
        ...     float(lin.bias.abs().sum())
        0.0
        >>> torch.equal(lin.weight, w)
        True
    """
    params = [p for p in params if p is not None]
    kept = [p.detach().clone() for p in params]
    try:
        with torch.no_grad():
            for p in params:
                p.zero_()
        yield
    finally:
        with torch.no_grad():
            for p, v in zip(params, kept):
                p.copy_(v)


def off_equivariant_fraction(weight: torch.Tensor, rep_in: Any = None, rep_out: Any = None,
                             basis: HomBasis | None = None) -> float:
    r"""``|W - P W|_F / |W|_F``: the fraction of a weight's norm outside ``Hom_G(rep_in, rep_out)``.

    ``P`` is the orthogonal projection onto the equivariant maps (from the block basis of
    :func:`rpp.reps.hom_blocks`; pass ``basis`` to reuse one). Works for any ``(out, in)`` matrix,
    e.g. the weight of a plain :class:`torch.nn.Linear` between representation spaces.
    """
    if basis is None:
        basis = HomBasis(rep_out, rep_in, dtype=torch.float64)
    w = weight.detach().to(torch.float64).cpu()
    basis = _float64_basis(basis)
    pw = basis.projector(w)
    norm = w.norm()
    return 0.0 if float(norm) == 0.0 else float((w - pw).norm() / norm)


@torch.no_grad()
def layer_report(model: nn.Module, linear_reps: Mapping[str, tuple[Any, Any]] | None = None) -> list[dict]:
    r"""Per-layer equivariance diagnostics.

    Rows (dicts with ``name``, ``kind``, ``off_fraction`` and, where defined, ``free_rms``):

    - :class:`RPPLinear`: ``off_fraction = |(A+B) - P(A+B)| / |A+B|`` (``P`` the projection onto
      the layer's equivariant subspace); ``free_rms`` = rms of ``B``.
    - :class:`EquivariantLinear`: ``off_fraction`` (0 up to round-off, a check).
    - :class:`RPPGatedNonlinearity`: ``free_rms`` = rms of the free swish gains (0: equivariant).
    - :class:`torch.nn.Linear` layers named in ``linear_reps`` (``name -> (rep_in, rep_out)``):
      ``off_fraction`` of their weight.
    """
    rows = []
    linear_reps = dict(linear_reps or {})
    for name, m in model.named_modules():
        if isinstance(m, EquivariantLinear):
            hb = m.weight_basis
            w = m.weight().detach().double()
            row = {"name": name, "kind": type(m).__name__,
                   "off_fraction": off_equivariant_fraction(w, basis=_float64_basis(hb))}
            if isinstance(m, RPPLinear):
                row["free_rms"] = float(_rms(m.weight_basic))
            rows.append(row)
        elif isinstance(m, RPPGatedNonlinearity):
            rows.append({"name": name, "kind": type(m).__name__, "off_fraction": float("nan"),
                         "free_rms": float(_rms(m.weight_basic))})
        elif isinstance(m, nn.Linear) and name in linear_reps:
            rin, rout = linear_reps[name]
            rows.append({"name": name, "kind": "Linear",
                         "off_fraction": off_equivariant_fraction(m.weight, rin, rout)})
    return rows


@torch.no_grad()
def free_fractions(model: nn.Module) -> dict[str, float]:
    r"""``|B|_F / (|A|_F + |B|_F)`` of every :class:`RPPLinear` (``A`` its equivariant weight, ``B`` the
    free one) and every :class:`RPPConv` with both paths (``A`` the convolution's weight, ``B`` the fully
    connected one), by module name: how far each layer has left its equivariant subspace (0 at ``B = 0``,
    also when ``A = B = 0``)."""
    from .conv import RPPConv

    out = {}
    for name, m in model.named_modules():
        if isinstance(m, RPPLinear):
            a, b = float(m.equivariant_weight().norm()), float(m.weight_basic.norm())
        elif isinstance(m, RPPConv) and m.conv is not None and m.linear is not None:
            a, b = float(m.conv.weight.norm()), float(m.linear.weight.norm())
        else:
            continue
        out[name] = free_share(b, a)
    return out


def free_share(free: float, equivariant: float) -> float:
    """``free / (equivariant + free)``; 0 for a layer whose weights are all zero (the zero map is
    equivariant: a run whose priors shrank a layer to nothing has not failed), NaN for NaN weights."""
    total = equivariant + free
    return free / total if total > 0 else (0.0 if total == 0 else float("nan"))


def _float64_basis(hb: HomBasis) -> HomBasis:
    if hb.basis_dtype_device() == (torch.float64, torch.device("cpu")):
        return hb
    import copy
    return copy.deepcopy(hb).to(device="cpu", dtype=torch.float64)
