"""How far a map is from equivariant: one relative error for models, matrices and bases."""

from __future__ import annotations

from typing import Any, Callable

import torch

from ..groups import Group

__all__ = ["equivariance_error", "scale_adjusted_equivariance_error"]


def _rms(t: torch.Tensor) -> torch.Tensor:
    return t.pow(2).mean().sqrt()


def _rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    """The original RPP code's ``rel_err``: rms(a - b) / (rms(a) + rms(b))."""
    return float(_rms(a - b) / (_rms(a) + _rms(b)).clamp_min(torch.finfo(a.dtype).tiny))


def _bind(rep: Any, group: Group | None) -> Any:
    if group is not None and not rep.is_bound:
        return rep(group)
    return rep


@torch.no_grad()
def equivariance_error(f: Callable[[torch.Tensor], torch.Tensor] | torch.Tensor, rep_in: Any, rep_out: Any,
                       group: Group | None = None, x: torch.Tensor | None = None, n_samples: int = 8,
                       generator: int | torch.Generator | None = 0) -> float:
    r"""Relative equivariance error of a model, a matrix or a basis of matrices, averaged over sampled g.

    For a callable ``f`` on inputs ``x``: ``err(g) = rms(f(rho_in(g) x) - rho_out(g) f(x)) /
    (rms(f(rho_in(g) x)) + rms(rho_out(g) f(x)))`` (the original RPP code's ``rel_err``). For a tensor
    ``f`` -- one matrix W (rep_out.size(), rep_in.size()), or a basis (rep_out.size() * rep_in.size(), r)
    of them as emlp's ``equivariance_error(W, repin, repout, G)`` takes -- the same with
    ``W rho_in(g)`` against ``rho_out(g) W`` (no inputs needed). The mean over ``n_samples`` elements
    (``group.samples``, fixed seed by default) is returned: 0 for an equivariant map up to round-off,
    at most 1.

    Args:
        f: a callable ``(batch, rep_in.size()) -> (batch, rep_out.size())`` (a scalar output of shape
            ``(batch,)`` is accepted), or a matrix / basis as above.
        rep_in, rep_out: representations (unbound ones are bound to ``group``).
        group: the group to sample from (default: the reps' group).
        x: inputs ``(batch, rep_in.size())`` for a callable ``f``.
        n_samples: number of group elements.
        generator: seed or ``torch.Generator`` for the samples.

    Examples:
        >>> from rpp.groups import O
        >>> from rpp.reps import V
        >>> G = O(3)
        >>> equivariance_error(torch.eye(3, dtype=torch.float64), V(G), V(G)) < 1e-12
        True
    """
    rep_in, rep_out = _bind(rep_in, group), _bind(rep_out, group)
    if group is None and rep_in.G != rep_out.G:
        raise ValueError(f"rep_in is a rep of {rep_in.G!r} and rep_out of {rep_out.G!r}: different groups "
                         "(view both as reps of one, e.g. with rep.lift)")
    group = group if group is not None else rep_in.G
    if group is None:
        raise ValueError("equivariance_error needs a group (or reps bound to one)")
    gs = group.samples(n_samples, generator=generator)
    if isinstance(f, torch.Tensor):
        n_out, n_in = rep_out.size(), rep_in.size()
        if f.numel() % (n_out * n_in) or f.shape[0] not in (n_out, n_out * n_in):
            raise ValueError(f"expected a matrix ({n_out}, {n_in}) or a basis ({n_out * n_in}, r), "
                             f"got {tuple(f.shape)}")
        W = f.reshape(n_out, n_in, -1).permute(2, 0, 1)  # (r, out, in)
        rin = rep_in.rho(gs).to(device=W.device, dtype=W.dtype)
        rout = rep_out.rho(gs).to(device=W.device, dtype=W.dtype)
        errs = [_rel_err(W @ ri, ro @ W) for ri, ro in zip(rin, rout)]
        return sum(errs) / len(errs)
    if x is None:
        raise ValueError("equivariance_error of a callable needs inputs x")
    rin = rep_in.rho(gs).to(device=x.device, dtype=x.dtype)
    rout = rep_out.rho(gs).to(device=x.device, dtype=x.dtype)
    y = f(x).reshape(x.shape[0], -1)
    errs = [_rel_err(f(x @ ri.T).reshape(x.shape[0], -1), y @ ro.T) for ri, ro in zip(rin, rout)]
    return sum(errs) / len(errs)


@torch.no_grad()
def scale_adjusted_equivariance_error(f: Callable[[torch.Tensor], torch.Tensor], rep_in: Any, rep_out: Any,
                                      group: Group, x: torch.Tensor, generator: int | torch.Generator | None = 0,
                                      batch: int = 500) -> float:
    r"""The original RPP code's measure of learned equivariance (its experiments/Ensembles,
    ``scale_adjusted_rel_err``): one group element per input, and ``mean|g - I|`` in the denominator.

    Over each batch of ``batch`` inputs, ``rms(f(rho_in(g_i) x_i) - rho_out(g_i) f(x_i)) /
    (rms(f(rho_in(g_i) x_i)) + rms(rho_out(g_i) f(x_i)) + mean|g_i - I|)`` (the rms and mean over the
    whole batch, ``g_i`` the group's own matrices), averaged over the batches. :func:`equivariance_error`
    applies each sampled element to every input and has no ``|g - I|`` term.

    Args:
        f: a callable ``(batch, rep_in.size()) -> (batch, rep_out.size())``.
        rep_in, rep_out: representations (unbound ones are bound to ``group``).
        group: the group to sample from.
        x: inputs ``(n, rep_in.size())``.
        generator: seed or ``torch.Generator`` for the samples.
        batch: inputs per batch (the original: its test loader's 500).

    Examples:
        >>> from rpp.groups import O
        >>> from rpp.reps import V
        >>> scale_adjusted_equivariance_error(lambda z: 2 * z, V, V, O(3), torch.randn(8, 3)) < 1e-6
        True
    """
    rep_in, rep_out = _bind(rep_in, group), _bind(rep_out, group)
    if isinstance(generator, int):
        generator = torch.Generator().manual_seed(generator)
    errs = []
    for xb in x.split(batch):
        gs = group.samples(len(xb), generator=generator)
        r_in, r_out = rep_in.rho(gs).to(xb), rep_out.rho(gs).to(xb)
        y1 = f((r_in @ xb[..., None])[..., 0]).reshape(len(xb), -1)
        y2 = (r_out @ f(xb).reshape(len(xb), -1, 1))[..., 0]
        shift = (gs - torch.eye(gs.shape[-1], dtype=gs.dtype)).abs().mean().to(xb)
        errs.append(float(_rms(y1 - y2) / (_rms(y1) + _rms(y2) + shift)))
    return sum(errs) / len(errs)

