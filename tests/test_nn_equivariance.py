"""Equivariance of the rpp.nn layers and models over the group zoo and the paper's representations."""
from __future__ import annotations

import pytest
import torch

from rpp.nn import (EMLP, EMLPH, RPPEMLP, BiLinear, EquivariantLinear, GatedNonlinearity, RPPEMLPH, RPPLinear,
                    equivariance_error, gated)
from rpp.reps import Scalar, T, V, uniform_rep
from rpp.testing import assert_equivariant
from zoo import GROUPS, PAPER, SMALL_REPS


GROUP_IDS = [n for n, _ in GROUPS]
GROUP_BY_ID = dict(GROUPS)


def _bound(rep, G):
    return rep if rep.is_bound else rep(G)


def _models_for(G, rin, rout, dtype, ch=24, num_layers=2, seed=0):
    torch.manual_seed(seed)
    return EMLP(rin, rout, G, ch=ch, num_layers=num_layers, dtype=dtype)


@pytest.mark.parametrize("gid", GROUP_IDS)
def test_emlp_equivariant_on_every_group(gid):
    G = GROUP_BY_ID[gid]
    rin, rout = (V + Scalar)(G), (V + Scalar)(G)
    for dtype in (torch.float64, torch.float32):
        model = _models_for(G, rin, rout, dtype)
        x = torch.randn(16, rin.size(), dtype=torch.float64)
        with torch.no_grad():
            assert model(x.to(dtype)).abs().max() > 1e-6  # not trivially equivariant
            assert_equivariant(model, rin, rout, G, x=x, dtype=dtype)


@pytest.mark.parametrize("name", sorted(PAPER))
def test_emlp_and_rpp_equivariant_on_paper_reps(name):
    G, rin, rout = PAPER[name]
    rin, rout = _bound(rin, G), _bound(rout, G)
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(16, rin.size(), generator=gen, dtype=torch.float64)
    for dtype in (torch.float64, torch.float32):
        model = _models_for(G, rin, rout, dtype, ch=48)
        with torch.no_grad():
            assert_equivariant(model, rin, rout, G, x=x, dtype=dtype)
    # RPP with the free pathway at zero is exactly as equivariant as EMLP; non-zero, it is not
    torch.manual_seed(0)
    rpp = RPPEMLP(rin, rout, G, ch=48, num_layers=2, dtype=torch.float64)
    with torch.no_grad():
        for p in rpp.free_parameters():
            p.normal_(0.0, 0.3)
        err_free = equivariance_error(rpp, rin, rout, G, x)
        rpp.zero_free_()
        assert_equivariant(rpp, rin, rout, G, x=x, dtype=torch.float64)
        err_zero = equivariance_error(rpp, rin, rout, G, x)
    assert err_zero < 1e-12
    assert err_free > 1e-3 > err_zero


@pytest.mark.parametrize("gid", ["O3", "SL3", "S5", "Z2xZ2", "custom_lie", "Ant_Z4"])
@pytest.mark.parametrize("pair", [("V", "T2"), ("mix", "mix"), ("T11", "Vd"), ("PV", "mix")])
def test_equivariant_linear_and_rpp_linear(gid, pair):
    G = GROUP_BY_ID[gid]
    rin, rout = SMALL_REPS[pair[0]](G), SMALL_REPS[pair[1]](G)
    torch.manual_seed(0)
    lin = EquivariantLinear(2 * rin, 3 * rout, dtype=torch.float64)
    assert_equivariant(lin, 2 * rin, 3 * rout, G)
    rpp = RPPLinear(2 * rin, 3 * rout, dtype=torch.float64)
    with torch.no_grad():
        rpp.weight_basic.zero_()
        rpp.bias_basic.zero_()
    assert_equivariant(rpp, 2 * rin, 3 * rout, G)


@pytest.mark.parametrize("gid", ["O3", "SO2eR3", "SL3", "S5", "Lorentz", "Ant_Z4", "Z2xZ2"])
def test_bilinear_and_gated_equivariant(gid):
    G = GROUP_BY_ID[gid]
    rep = gated(uniform_rep(40, G))
    torch.manual_seed(0)
    for rank in (None, 2):
        bl = BiLinear(rep, rep, G, rank=rank, dtype=torch.float64)
        x = torch.randn(8, rep.size(), dtype=torch.float64)
        assert bl(x).abs().max() > 1e-6
        assert_equivariant(bl, rep, rep, G, x=x)
    act = GatedNonlinearity(uniform_rep(40, G))
    assert_equivariant(act, rep, uniform_rep(40, G), G)


def test_bilinear_matches_emlp_formula():
    """out_o[c] = sum_{n,j} theta[c,n,j] M(t_n) @ x_i[j], computed naively per sample."""
    from rpp.groups import O
    G = O(3)
    rep = gated(uniform_rep(128, G))
    torch.manual_seed(0)
    bl = BiLinear(rep, rep, G, rank=None, dtype=torch.float64)
    x = torch.randn(5, rep.size(), dtype=torch.float64)
    ref = torch.zeros(5, rep.size(), dtype=torch.float64)
    out_types = {}
    for atom, idx in rep.component_indices():
        out_types.setdefault(atom, []).append(idx)
    for j, p in enumerate(bl.paths):
        t_flat, i_flat = bl._path_index[j]
        mat = x[:, t_flat].view(5, p.n, p.d_o, p.d_i)
        xi = x[:, i_flat].view(5, p.m_i, p.d_i)
        out = torch.einsum("cnj,bnoe,bje->bco", bl.coefficients(j), mat, xi)
        o_idx = torch.stack(out_types[p.o])  # (m_o, d_o)
        ref[:, o_idx.reshape(-1)] += out.reshape(5, -1)
    torch.testing.assert_close(bl(x), ref, rtol=1e-12, atol=1e-12)
    assert {(str(p.t), str(p.i), str(p.o)) for p in bl.paths} >= {("V", "V", "Scalar"), ("V^2", "V", "V"),
                                                               ("V", "Scalar", "V"), ("V^3", "V", "V^2")}


def test_hamiltonian_models_and_dynamics_equivariant():
    G, rin, _ = PAPER["pendulum"]
    rin = rin(G)
    torch.manual_seed(0)
    for cls in (EMLPH, RPPEMLPH):
        model = cls(rin, Scalar, G, ch=32, num_layers=2, dtype=torch.float64)
        if cls is RPPEMLPH:
            model.zero_free_()
        z = torch.randn(6, rin.size(), dtype=torch.float64)
        assert model(z).shape == (6,)
        assert_equivariant(lambda x: model(x)[:, None], rin, Scalar(G), G, x=z)
        # J grad H: the state (q1, q2, p1, p2) transforms as 4V, and so does its time derivative
        assert_equivariant(lambda x: model.dynamics(x, create_graph=False), rin, rin, G, x=z)


def test_float64_precision_survives_dtype_round_trip():
    """Bases keep float64 master copies: build in float32, .double() -> full float64 equivariance."""
    G, rin, rout = PAPER["inertia"]
    rin, rout = rin(G), rout(G)
    torch.manual_seed(0)
    model = EMLP(rin, rout, G, ch=32, num_layers=2)  # float32
    assert model.network[0].linear.weight_basis.basis0.dtype == torch.float32
    model = model.double()
    assert_equivariant(model, rin, rout, G, dtype=torch.float64)
    model.float()
    assert_equivariant(model, rin, rout, G, dtype=torch.float32)


def test_uniform_rep_hidden_layers_and_tensor_outputs():
    from rpp.groups import SO
    G = SO(3)
    rin, rout = (2 * V + T(2))(G), (T(2) + Scalar)(G)
    torch.manual_seed(0)
    model = EMLP(rin, rout, G, ch=[30, uniform_rep(20, G)], dtype=torch.float64)
    assert len(model.network) == 3
    assert_equivariant(model, rin, rout, G)
