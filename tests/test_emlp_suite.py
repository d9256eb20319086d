"""emlp's own tests/equivariance_tests.py, ported to rpp: the same groups (but U(n) and SU(n), which rpp
does not support: see tests/test_emlp_conformance.py), reps, size gates and tolerances. Elements come from
``G.samples``; ``bilinear_weights`` is :meth:`rpp.nn.BiLinear.weight_matrix`.

By default two gates are tighter than emlp's, to keep the suite at about two minutes: tensors T(p, q) up
to ``num_constraints * d^(3(p+q)) <= 1e9`` (emlp: 1e11) and uniform_rep(128) for the large
representations (emlp: 256). ``RPP_EMLP_SUITE=full`` runs emlp's gates: 145 passed in 12 min here
(2 cores shared with three other processes; SL(3) up to rank 7 takes 4 of them).
"""
import os

import pytest
import torch

from rpp.groups import (C, D, GL, O, S, SL, SO, SO11p, SO13, SO13p, O13, Sp, Z, Cube, RubiksCube, ZksZnxZn)
from rpp.nn import BiLinear
from rpp.reps import T, V, uniform_rep

DT = torch.float64
N = 5
FULL = os.environ.get("RPP_EMLP_SUITE") == "full"
RANK_GATE = 1e11 if FULL else 1e9
LARGE_CH = 256 if FULL else 128


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("RPP_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "rpp_cache"))


def rel_error(t1, t2):
    error = (t1 - t2).abs().pow(2).mean().sqrt()
    scale = t1.abs().pow(2).mean().sqrt() + t2.abs().pow(2).mean().sqrt()
    return float(error / scale.clamp_min(1e-7))


def scale_adjusted_rel_error(t1, t2, g):
    """emlp's, per sample: the error relative to the tensors' scale or, if larger, g's distance from I."""
    dims = tuple(range(1, t1.ndim))
    error = (t1 - t2).abs().pow(2).mean(dims).sqrt()
    tscale = t1.abs().pow(2).mean(dims).sqrt() + t2.abs().pow(2).mean(dims).sqrt()
    gscale = (g - torch.eye(g.shape[-1], dtype=g.dtype)).abs().pow(2).mean((1, 2)).sqrt()
    return float((error / torch.maximum(tscale, gscale).clamp_min(1e-7)).mean())


GROUPS = ([SO(n) for n in [2, 3, 4]] + [O(n) for n in [2, 3, 4]] + [SL(n) for n in [2, 3, 4]]
          + [GL(n) for n in [2, 3, 4]] + [C(k) for k in [2, 3, 4, 8]] + [D(k) for k in [2, 3, 4, 8]]
          + [S(n) for n in [2, 4, 6]] + [Z(n) for n in [2, 4, 6]] + [SO11p(), SO13p(), SO13(), O13()]
          + [Sp(n) for n in [1, 3]] + [RubiksCube(), Cube(), ZksZnxZn(2, 2), ZksZnxZn(4, 4)])
IDS = [repr(G) for G in GROUPS]


def _symmetric_error(rep, v, gs):
    gv = rep.rho(gs) @ v
    return scale_adjusted_rel_error(gv, v.expand_as(gv), gs)


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_sum(G):
    rep = (T(0, 2) + 3 * (T(0, 0) + T(1, 0)) + T(0, 0) + T(1, 1) + 2 * T(1, 0) + T(0, 2) + T(0, 1) + 3 * T(0, 2)
           + T(2, 0))(G)
    if G.num_constraints() * rep.size() > 1e11 or rep.size() ** 2 > 10 ** 7:
        return
    v = rep.equivariant_projector() @ torch.rand(rep.size(), dtype=DT)
    assert _symmetric_error(rep, v, G.samples(N, generator=0)) < 1e-4


@pytest.mark.parametrize("G", [G for G in GROUPS if G.d < 5], ids=[repr(G) for G in GROUPS if G.d < 5])
def test_prod(G):
    rep = (T(0, 1) * T(0, 0) * T(1, 0) ** 2 * T(1, 0) * T(0, 0) ** 3 * T(0, 1))(G)
    if G.num_constraints() * rep.size() > 1e11 or rep.size() ** 2 > 10 ** 7:
        return
    Q = rep.equivariant_basis()
    v = Q @ torch.rand(Q.shape[-1], dtype=DT)
    assert _symmetric_error(rep, v, G.samples(N, generator=0)) < 1e-4


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_high_rank_representations(G):
    r = 10
    for p in range(r + 1):
        for q in range(r - p + 1):
            if G.num_constraints() * G.d ** (3 * (p + q)) > RANK_GATE:
                continue
            if G.is_orthogonal and q > 0:
                continue
            rep = T(p, q)(G)
            v = rep.equivariant_projector() @ torch.rand(rep.size(), dtype=DT)
            assert _symmetric_error(rep, v, G.samples(N, generator=0)) < 1e-4, (p, q)


MATRIX_CASES = [
    (SO(3), T(1) + 2 * T(0), T(1) + T(2) + 2 * T(0) + T(1)),
    (SO(3), 5 * T(0) + 5 * T(1), 3 * T(0) + T(2) + 2 * T(1)),
    (SO(3), 5 * (T(0) + T(1)), 2 * (T(0) + T(1)) + T(2) + T(1)),
    (SO(4), T(1) + 2 * T(2), (T(0) + T(3)) * T(0)),
    (SO13p(), T(2) + 4 * T(1, 0) + T(0, 1), 10 * T(0) + 3 * T(1, 0) + 3 * T(0, 1) + T(0, 2) + T(2, 0) + T(1, 1)),
    (Sp(2), (V + 2 * V ** 2) * (V.T + 1 * V).T + V.T, 3 * V ** 0 + V + V * V.T),
]


@pytest.mark.parametrize("G,repin,repout", MATRIX_CASES, ids=[f"{c[0]!r}-{i}" for i, c in enumerate(MATRIX_CASES)])
def test_equivariant_matrix(G, repin, repout):
    repin, repout = repin(G), repout(G)
    repW = repin >> repout
    W = torch.rand(repout.size(), repin.size(), dtype=DT)
    W = (repW.equivariant_projector() @ W.reshape(-1)).reshape(*W.shape)
    x = torch.rand(N, repin.size(), dtype=DT)
    gs = G.samples(N, generator=0)
    ring, routg = repin.rho(gs), repout.rho(gs)
    Wgx = (ring @ x[..., None])[..., 0] @ W.T
    gWx = (routg @ (x @ W.T)[..., None])[..., 0]
    assert rel_error(Wgx, gWx) < 1e-4
    gvecW = repW.rho(gs) @ W.reshape(-1)
    assert scale_adjusted_rel_error(gvecW, W.reshape(-1).expand_as(gvecW), gs) < 1e-4


@pytest.mark.parametrize("G,repin,repout", [
    (SO(3), 5 * T(0) + 5 * T(1), 3 * T(0) + T(2) + 2 * T(1)),
    (SO13p(), 4 * T(1, 0), 10 * T(0) + 3 * T(1, 0) + 3 * T(0, 1) + T(0, 2) + T(2, 0) + T(1, 1)),
], ids=["SO3", "SO13p"])
def test_bilinear_layer(G, repin, repout):
    repin, repout = repin(G), repout(G)
    torch.manual_seed(0)
    bl = BiLinear(repin, repout, G, rank=None, dtype=DT).requires_grad_(False)
    x = torch.rand(N, repin.size(), dtype=DT)
    gs = G.samples(N, generator=0)
    ring, routg = repin.rho(gs), repout.rho(gs)
    gx = (ring @ x[..., None])[..., 0]
    Wxx = (bl.weight_matrix(x) @ x[..., None])[..., 0]
    gWxx = (routg @ Wxx[..., None])[..., 0]
    Wgxgx = (bl.weight_matrix(gx) @ gx[..., None])[..., 0]
    assert rel_error(Wgxgx, gWxx) < 1e-4


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_large_representations(G):
    rep = uniform_rep(LARGE_CH, G)
    repW = rep >> rep
    W = torch.rand(rep.size(), rep.size(), dtype=DT)
    W = (repW.equivariant_projector() @ W.reshape(-1)).reshape(*W.shape)
    x = torch.rand(N, rep.size(), dtype=DT)
    gs = G.samples(N, generator=0)
    R = rep.rho(gs)
    Wgx = (R @ x[..., None])[..., 0] @ W.T
    gWx = (R @ (x @ W.T)[..., None])[..., 0]
    errs = [scale_adjusted_rel_error(Wgx[i:i + 1], gWx[i:i + 1], gs[i:i + 1]) for i in range(N)]
    assert sum(errs) / N < 1e-4
