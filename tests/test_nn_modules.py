"""rpp.nn module behaviour: priors, state_dict round trips, dtype/device, torch.compile, diagnostics,
RPP convolutions, the MLP baseline and the HNN vector field."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from rpp.groups import O, SO2eR3
from rpp.nn import (EMLP, MLP, MLPH, RPPEMLP, ConvNet, EquivariantLinear, HomBasis, RPPConv, RPPConvNet,
                    RPPGatedNonlinearity, RPPLinear, equivariance_error, hamiltonian_dynamics, layer_report,
                    kernels, off_equivariant_fraction, prior_var_from_wd, wd_from_prior_var)
from rpp.reps import Scalar, V, clear_memory_cache, set_cache_dir

ROOT = Path(__file__).resolve().parents[1]
G = O(3)
RIN, ROUT = (5 * Scalar + 5 * V)(G), (V ** 2)(G)


def _rpp(seed=0, **kw):
    torch.manual_seed(seed)
    return RPPEMLP(RIN, ROUT, G, ch=48, num_layers=2, **kw)


# ---- priors -----------------------------------------------------------------------------------
def test_prior_penalty_matches_its_formula():
    model = _rpp(equiv_prior_var=7.0, basic_prior_var=0.5)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_()
    eq = sum(c.pow(2).sum() for m in model.modules() if isinstance(m, RPPLinear) for c in m.weight_coeffs)
    basic = sum(m.weight_basic.pow(2).sum() for m in model.modules()
                if isinstance(m, (RPPLinear, RPPGatedNonlinearity)))
    expected = eq / (2 * 7.0) + basic / (2 * 0.5)
    torch.testing.assert_close(model.prior_penalty(include_bias=False), expected)
    eq_b = sum(c.pow(2).sum() for m in model.modules() if isinstance(m, RPPLinear) for c in m.bias_coeffs)
    basic_b = sum(m.bias_basic.pow(2).sum() for m in model.modules() if isinstance(m, RPPLinear))
    torch.testing.assert_close(model.prior_penalty(), expected + eq_b / (2 * 7.0) + basic_b / (2 * 0.5))
    # the penalty on coefficients is the penalty on the equivariant weight: the basis is orthonormal
    lin = model.network[0].linear
    torch.testing.assert_close(sum(c.pow(2).sum() for c in lin.weight_coeffs), lin.equivariant_weight().pow(2).sum())
    # EMLP and MLP have flat priors unless asked
    assert EMLP(RIN, ROUT, G, ch=24, num_layers=1).prior_penalty() == 0.0
    mlp = MLP(RIN, ROUT, G, ch=16, num_layers=1, prior_var=2.0)
    torch.testing.assert_close(mlp.prior_penalty(include_bias=False),
                               sum(m.weight.pow(2).sum() for m in mlp.net if isinstance(m, nn.Linear)) / 4.0)


def test_prior_penalty_gradient_is_weight_decay():
    """d/dw [penalty / n] = 2 * wd * w with wd = 1 / (2 n var): the original code's weight decay."""
    n = 1000
    model = _rpp(equiv_prior_var=1e6, basic_prior_var=3.0)
    (model.prior_penalty() / n).backward()
    lin = model.network[0].linear
    torch.testing.assert_close(lin.weight_basic.grad, 2 * wd_from_prior_var(3.0, n) * lin.weight_basic.detach())
    torch.testing.assert_close(lin.weight_coeff.grad, 2 * wd_from_prior_var(1e6, n) * lin.weight_coeff.detach())
    assert prior_var_from_wd(wd_from_prior_var(3.0, n), n) == pytest.approx(3.0)


def test_rpp_init_is_nearly_equivariant_and_free_path_grows_error():
    model = _rpp()
    x = torch.randn(64, RIN.size())
    err0 = equivariance_error(model, RIN, ROUT, G, x)
    assert 1e-7 < err0 < 0.05  # free paths start at 1e-3 of a standard init
    with torch.no_grad():
        for p in model.free_parameters():
            p.mul_(100.0)
    assert equivariance_error(model, RIN, ROUT, G, x) > 3 * err0


# ---- persistence, dtype, compile --------------------------------------------------------------
_CHILD = r"""
import sys, json, torch
sys.path.insert(0, sys.argv[1])
from rpp.groups import O
from rpp.reps import Scalar, V
from rpp.nn import RPPEMLP, EMLP
torch.set_num_threads(1)  # as the parent: bit-exact means the same arithmetic (MKL picks threads by load)
G = O(3)
torch.manual_seed(12345)  # a different seed: every value must come from the state dict
kind = sys.argv[3]
cls = RPPEMLP if kind == "rpp" else EMLP
model = cls(5 * Scalar + 5 * V, V ** 2, G, ch=48, num_layers=2, dtype=torch.float64)
model.load_state_dict(torch.load(sys.argv[2] + ".pt"))
x = torch.load(sys.argv[2] + ".x.pt")
with torch.no_grad():
    torch.save(model(x), sys.argv[2] + ".y.pt")
"""


def _reload_in_child(base: str, kind: str, cache_dir: Path) -> torch.Tensor:
    env = dict(os.environ, RPP_CACHE_DIR=str(cache_dir))
    if not kernels.available(torch.zeros(1, dtype=torch.float64)):  # the same arithmetic as this process
        env["RPP_NO_KERNELS"] = "1"
    subprocess.run([sys.executable, "-c", _CHILD, str(ROOT), base, kind], check=True, timeout=120, env=env)
    return torch.load(base + ".y.pt")


@pytest.mark.parametrize("kind", ["rpp", "emlp"])
def test_state_dict_reload_in_new_process_is_bit_exact(tmp_path, kind):
    # The bases are derived, not saved: bit-exact needs the child to read the bases the parent used.
    # Earlier tests leave bases solved elsewhere (other cache dirs, other thread counts) in this process's
    # memory cache, so the parent solves afresh into a cache dir of its own and hands it to the child.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the child (MKL picks threads by load otherwise)
    set_cache_dir(tmp_path / "cache")
    clear_memory_cache()
    try:
        torch.manual_seed(0)
        cls = RPPEMLP if kind == "rpp" else EMLP
        model = cls(RIN, ROUT, G, ch=48, num_layers=2, dtype=torch.float64)
        with torch.no_grad():
            for p in model.parameters():
                p.add_(0.01 * torch.randn_like(p))
        x = torch.randn(32, RIN.size(), dtype=torch.float64)
        base = str(tmp_path / "m")
        torch.save(model.state_dict(), base + ".pt")
        torch.save(x, base + ".x.pt")
        with torch.no_grad():
            y = model(x)
        assert torch.equal(_reload_in_child(base, kind, tmp_path / "cache"), y)
        # a child that solves its bases itself agrees to rounding: bases are canonical, not bit-stable
        torch.testing.assert_close(_reload_in_child(base, kind, tmp_path / "fresh"), y, rtol=1e-10, atol=1e-12)
    finally:
        set_cache_dir(None)
        clear_memory_cache()
        torch.set_num_threads(threads)
    # only parameters are saved: bases and index tables are derived from the config
    assert all(k.endswith(("weight_coeff", "bias_coeff", "weight_in", "weight_out", "weight_basic", "bias_basic"))
               for k in model.state_dict())


def test_dtype_and_device_moves():
    model = _rpp()
    assert all(p.dtype == torch.float32 for p in model.parameters())
    x = torch.randn(4, RIN.size())
    y32 = model(x)
    model.double()
    assert all(b.dtype in (torch.float64, torch.long) for b in model.buffers())
    torch.testing.assert_close(model(x.double()).float(), y32, rtol=1e-5, atol=1e-6)
    model.to("cpu")  # devices go through the same _apply path
    m64 = RPPEMLP(RIN, ROUT, G, ch=24, num_layers=1, dtype=torch.float64)
    assert m64(torch.randn(3, RIN.size(), dtype=torch.float64)).dtype == torch.float64


def test_torch_compile_traces_whole_model_with_backward():
    torch.manual_seed(0)
    model = RPPEMLP(RIN, ROUT, G, ch=24, num_layers=1)
    x = torch.randn(8, RIN.size())
    compiled = torch.compile(model, backend="aot_eager", fullgraph=True)  # one graph, no breaks
    torch.testing.assert_close(compiled(x), model(x), rtol=1e-5, atol=1e-6)
    compiled(x).pow(2).sum().backward()
    assert model.network[0].linear.weight_coeff.grad is not None


@pytest.mark.slow
def test_torch_compile_inductor_forward():
    """The default (inductor) backend: ~20 s of compilation on 2 CPU cores, forward only."""
    torch.manual_seed(0)
    model = RPPEMLP(RIN, ROUT, G, ch=24, num_layers=1)
    x = torch.randn(8, RIN.size())
    compiled = torch.compile(model, fullgraph=True)
    with torch.no_grad():
        torch.testing.assert_close(compiled(x), model(x), rtol=1e-5, atol=1e-5)


# ---- diagnostics ------------------------------------------------------------------------------
def test_layer_report_and_off_equivariant_fraction():
    model = _rpp()
    rows = {r["name"]: r for r in layer_report(model)}
    lin = rows["network.0.linear"]
    assert lin["kind"] == "RPPLinear" and 0 < lin["off_fraction"] < 0.01
    assert rows["network.0.nonlinearity"]["free_rms"] == pytest.approx(1e-3)
    model.zero_free_()
    assert all(r["off_fraction"] < 1e-6 for r in layer_report(model) if r["kind"] != "RPPGatedNonlinearity")
    # a plain Linear between representation spaces: random weights are mostly off the subspace,
    # their projection is entirely on it
    plain = nn.Linear(RIN.size(), ROUT.size())
    frac = off_equivariant_fraction(plain.weight, RIN, ROUT)
    assert 0.5 < frac <= 1.0
    hb = HomBasis(ROUT, RIN, dtype=torch.float64)
    proj = hb.projector(plain.weight.detach().double())
    assert off_equivariant_fraction(proj, basis=hb) < 1e-12
    assert off_equivariant_fraction(proj + 0.1 * torch.randn_like(proj), basis=hb) > 0.01
    rows = layer_report(nn.Sequential(plain), linear_reps={"0": (RIN, ROUT)})
    assert rows[0]["off_fraction"] == pytest.approx(frac)


def test_equivariance_error_separates_models():
    x = torch.randn(64, RIN.size(), dtype=torch.float64)
    torch.manual_seed(0)
    emlp = EMLP(RIN, ROUT, G, ch=48, num_layers=2, dtype=torch.float64)
    mlp = MLP(RIN, ROUT, G, ch=48, num_layers=2, dtype=torch.float64)
    assert equivariance_error(emlp, RIN, ROUT, G, x) < 1e-12
    assert equivariance_error(mlp, RIN, ROUT, G, x) > 0.1
    assert equivariance_error(mlp, V + Scalar + 4 * (Scalar + V), V ** 2, G, x) > 0.1  # unbound reps ok


# ---- convolutions -----------------------------------------------------------------------------
def test_rpp_conv_is_conv_plus_fully_connected():
    torch.manual_seed(0)
    layer = RPPConv(3, 5, 3, image_size=(8, 6), stride=2, equiv_prior_var=2.0, basic_prior_var=0.25)
    x = torch.randn(4, 3, 8, 6)
    y = layer(x)
    assert y.shape == (4, 5, 4, 3) and layer.out_size == (4, 3)
    expected = layer.conv(x) + layer.linear(x.flatten(1)).view(4, 5, 4, 3)
    torch.testing.assert_close(y, expected)
    with torch.no_grad():
        layer.linear.weight.zero_()
        layer.linear.bias.zero_()
    torch.testing.assert_close(layer(x), layer.conv(x))
    pen = layer.conv.weight.pow(2).sum() / 4.0 + layer.linear.weight.pow(2).sum() / 0.5
    torch.testing.assert_close(layer._prior_penalty(include_bias=False), pen)
    torch.testing.assert_close(layer._prior_penalty(), pen + layer.conv.bias.pow(2).sum() / 4.0)  # linear bias is 0
    # the conv path alone is translation equivariant (circular shift of an input zero at the border)
    conv_only = RPPConv(1, 2, 3, image_size=10, linear=False)
    img = torch.zeros(1, 1, 10, 10)
    img[0, 0, 3:5, 3:6] = torch.randn(2, 3)
    torch.testing.assert_close(conv_only(torch.roll(img, (2, 1), (2, 3))), torch.roll(conv_only(img), (2, 1), (2, 3)))


def test_rpp_conv_net_shapes_and_training_step():
    torch.manual_seed(0)
    for net in (RPPConvNet(alpha=1, image_size=16), ConvNet(alpha=1, image_size=16),
                RPPConvNet(alpha=1, image_size=16, mode="fc")):
        x = torch.randn(3, 3, 16, 16)
        out = net(x)
        assert out.shape == (3, 10)
        loss = nn.functional.cross_entropy(out, torch.tensor([0, 1, 2])) + net.prior_penalty() / 100
        loss.backward()
    assert ConvNet(alpha=1, image_size=16).prior_penalty() != 0.0  # conv prior only


# ---- MLP and HNN ------------------------------------------------------------------------------
def test_mlp_signature_and_hnn_dynamics():
    mlp = MLP(RIN, ROUT, G, ch=32, num_layers=3)
    assert mlp(torch.randn(7, RIN.size())).shape == (7, ROUT.size())
    assert sum(isinstance(m, nn.Linear) for m in mlp.net) == 4
    z = torch.randn(5, 4)
    torch.testing.assert_close(hamiltonian_dynamics(lambda s: 0.5 * (s ** 2).sum(-1), z),
                               torch.cat([z[:, 2:], -z[:, :2]], -1))
    H = SO2eR3()
    hm = MLPH(4 * V, 1, H, ch=16, num_layers=2)
    zz = torch.randn(6, 12, requires_grad=False)
    f = hm.dynamics(zz, create_graph=True)
    assert f.shape == (6, 12) and f.requires_grad
    f.pow(2).sum().backward()  # trainable through the vector field (double backward)
    assert hm.net[0].weight.grad is not None


def test_reset_parameters_and_repr():
    model = _rpp()
    before = [p.detach().clone() for p in model.parameters()]
    torch.manual_seed(99)
    model.reset_parameters()
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters()))
    text = repr(model)
    assert "RPPLinear" in text and "equiv_prior_var" in text and "BiLinear" in text
    lin = EquivariantLinear(RIN, ROUT, bias=False)
    assert lin.bias() is None and lin(torch.randn(2, RIN.size())).shape == (2, 9)


@pytest.mark.parametrize("force_gather", [False, True])
@pytest.mark.parametrize("sparse", [False, True])
def test_hom_basis_assembly_matches_blocks(force_gather, sparse, monkeypatch):
    """W from the blocks' definition, for contiguous and for scattered (tensor product) layouts,
    with the one-shot sparse assembly and with the per-block (grid / gather) paths."""
    from rpp.reps import hom_blocks
    if force_gather:
        monkeypatch.setattr(HomBasis, "max_grid_pieces", 0)
    if not sparse:
        monkeypatch.setattr(HomBasis, "max_sparse_nnz", 0)
    for rin, rout in [(RIN, (Scalar + V + V ** 2)(G)), ((V + Scalar)(G) * (V + Scalar)(G), (2 * V + Scalar)(G))]:
        hb = HomBasis(rout, rin, dtype=torch.float64)
        assert (hb._grid is None) == force_gather
        assert hb._sparse == sparse
        # round-off of the solver is snapped to exact zeros (no tiny / subnormal entries in W)
        assert all(((q == 0) | (q.abs() > 1e-9)).all() for q in hb.bases())
        coeffs = [torch.randn(s, dtype=torch.float64) for s in hb.coeff_shapes]
        ref = torch.zeros(rout.size(), rin.size(), dtype=torch.float64)
        for blk, c, q in zip(hom_blocks(rin, rout), coeffs, hb.bases()):
            vals = torch.einsum("abk,dek->adbe", c, q)
            for a in range(c.shape[0]):
                for b in range(c.shape[1]):
                    ref[blk.out_index[a][:, None], blk.in_index[b][None, :]] = vals[a, :, b, :]
        torch.testing.assert_close(hb.assemble(coeffs), ref, rtol=0, atol=1e-14)
        # projection: coefficients of an assembled W come back exactly (orthonormal blocks)
        for c0, c1 in zip(coeffs, hb.project(ref)):
            torch.testing.assert_close(c0, c1)


@pytest.mark.parametrize("cls", ["EMLP", "RPPEMLP"])
@pytest.mark.parametrize("task", ["inertia", "mujoco_Ant", "mujoco_Humanoid"])
def test_frozen_weights_give_the_same_function(task, cls, monkeypatch):
    """Inside ``frozen_weights`` an EMLP runs as one plan of dense matrices (no module's forward is
    called) and computes what it computes outside, in float64, with gates (O(3), SO(2)) and without
    (Z(4)); a parameter change is still seen after the block."""
    import rpp.nn as rnn
    from rpp.nn import frozen_weights
    from rpp.nn.emlp import EMLPBlock
    from zoo import PAPER

    G, rep_in, rep_out = PAPER[task]
    torch.manual_seed(0)
    model = getattr(rnn, cls)(rep_in, rep_out, G, ch=32, num_layers=2, dtype=torch.float64)
    if cls == "RPPEMLP":  # free paths of the size a trained model has, not 1e-3
        with torch.no_grad():
            for p in model.free_parameters():
                p.normal_(0.0, 0.3)
    x = torch.randn(7, int(rep_in(G).size()), dtype=torch.float64)
    with torch.no_grad():
        want = model(x)
        with frozen_weights():
            got1 = model(x)
            monkeypatch.setattr(EMLPBlock, "forward_t", lambda self, xt: pytest.fail("module forward called"))
            got2 = model(x)
            monkeypatch.undo()
    torch.testing.assert_close(got1, want, rtol=1e-12, atol=1e-12)
    assert torch.equal(got1, got2)
    bilinear = model.network[1].bilinear  # a layer called on its own inside the block: its cached stages
    h = torch.randn(5, bilinear.in_features, dtype=torch.float64)
    with torch.no_grad():
        want_b = bilinear(h)
        with frozen_weights():
            got_b = bilinear(h), bilinear(h)
    torch.testing.assert_close(got_b[0], want_b, rtol=1e-12, atol=1e-12)
    assert torch.equal(*got_b)
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(1.1)
        with frozen_weights():
            after = model(x)
    assert not torch.allclose(after, want)


@pytest.mark.parametrize("env", ["Hopper-v5", "Walker2d-v5", "Ant-v5"])
def test_one_to_one_assembly_equals_the_scatter(env, monkeypatch):
    """Where every entry of W comes from at most one coefficient (the MuJoCo nets' permutation reps),
    W is one gather; it must equal the general gather-multiply-scatter, values and gradients."""
    from rpp.nn import RPPLinear
    from rpp.rl import symmetries
    from rpp.rl.networks import RPPActor

    sym = symmetries.get(env)
    torch.manual_seed(0)
    layers = [m for m in RPPActor(sym).double().modules() if isinstance(m, RPPLinear)]
    assert any(m.weight_basis._one_to_one for m in layers)  # the fast path is taken somewhere
    monkeypatch.setattr(HomBasis, "use_one_to_one", False)
    for m in layers:
        hb = m.weight_basis
        if not hb._one_to_one:
            continue
        ref = HomBasis(m.rep_out, m.rep_in, dtype=torch.float64)
        assert ref._sparse and not ref._one_to_one
        c = torch.randn(hb.dim, dtype=torch.float64, requires_grad=True)
        g = torch.randn(hb.out_size, hb.in_size, dtype=torch.float64)
        w1, w2 = hb.assemble(c), ref.assemble(c)
        torch.testing.assert_close(w1, w2, rtol=0, atol=0)
        (d1,) = torch.autograd.grad((w1 * g).sum(), c)
        (d2,) = torch.autograd.grad((w2 * g).sum(), c)
        torch.testing.assert_close(d1, d2, rtol=1e-15, atol=1e-15)
        assert hb.assemble(c.detach().float().double()).dtype == torch.float64
        torch.testing.assert_close(hb.float().assemble(c.detach().float()), w2.detach().float())


def test_prior_protocol_is_public():
    """A user's layer joins a model's prior by defining ``own_prior_penalty`` (the name before 0.2,
    ``_prior_penalty``, still counts); each module is counted once."""
    from rpp.nn.priors import prior_penalty

    class Mine(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.full((3,), 2.0))

        def own_prior_penalty(self, include_bias: bool = True):
            return self.w.pow(2).sum() / 2.0

    class Old(Mine):
        own_prior_penalty = None

        def _prior_penalty(self, include_bias: bool = True):
            return self.w.sum()

    mine = Mine()
    model = torch.nn.Sequential(mine, torch.nn.Linear(2, 2), Old(), mine)
    assert float(prior_penalty(model).detach()) == pytest.approx(6.0 + 6.0)

    # or by declaring its tensors' variances through the PriorLayer mixin, as rpp's own layers do
    from rpp.nn import BiLinear, EquivariantLinear, PriorLayer, RPPConv, RPPGatedNonlinearity, RPPLinear

    class Grouped(PriorLayer, torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.a, self.b = torch.nn.Parameter(torch.ones(2)), torch.nn.Parameter(torch.ones(4))

        def own_prior_groups(self, include_bias: bool = True):
            return [(0.5, [self.a]), (None, [self.b])]  # b: flat

    grouped = Grouped()
    assert float(grouped.own_prior_penalty().detach()) == float(grouped._prior_penalty().detach()) == 2.0
    assert float(prior_penalty(torch.nn.Sequential(mine, grouped)).detach()) == pytest.approx(6.0 + 2.0)
    assert all(issubclass(c, PriorLayer)
               for c in (EquivariantLinear, RPPLinear, BiLinear, RPPGatedNonlinearity, RPPConv))


@pytest.mark.parametrize("include_bias", [True, False])
def test_prior_penalty_groups_equal_the_per_tensor_sum(include_bias):
    """prior_penalty sums each variance's tensors in one product (rpp's layers declare
    own_prior_groups): the value and its gradient equal the per-tensor sum of |t|^2 / (2 var)."""
    from rpp.groups import SO
    from rpp.nn import RPPEMLP, BiLinear, RPPGatedNonlinearity, RPPLinear
    from rpp.nn.priors import gaussian_penalty
    from rpp.reps import Scalar, V

    G = SO(3)
    torch.manual_seed(0)
    model = RPPEMLP(2 * V + Scalar, V, G, ch=24, num_layers=2, equiv_prior_var=7.0, basic_prior_var=3.0,
                    bilinear_prior_var=5.0).double()
    ref = 0.0
    for m in model.modules():
        if isinstance(m, RPPLinear):
            ref = ref + m.weight_coeff.pow(2).sum() / 14 + m.weight_basic.pow(2).sum() / 6
            if include_bias:
                ref = ref + m.bias_coeff.pow(2).sum() / 14 + m.bias_basic.pow(2).sum() / 6
        elif isinstance(m, RPPGatedNonlinearity):
            ref = ref + m.weight_basic.pow(2).sum() / 6
        elif isinstance(m, BiLinear):
            ref = ref + sum(p.pow(2).sum() for p in m.parameters()) / 10
    pen = model.prior_penalty(include_bias=include_bias)
    torch.testing.assert_close(pen, ref, rtol=1e-12, atol=0)
    params = list(model.parameters())
    for a, b in zip(torch.autograd.grad(pen, params, allow_unused=True, materialize_grads=True),
                    torch.autograd.grad(ref, params, allow_unused=True, materialize_grads=True)):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-15)
    # one layer alone, and tensors of two dtypes (summed one by one)
    lin = model.network[0].linear
    torch.testing.assert_close(lin.own_prior_penalty(include_bias),
                               sum(gaussian_penalty(ts, v) for v, ts in lin.own_prior_groups(include_bias)))
    mixed = gaussian_penalty([torch.ones(3), torch.ones(2, dtype=torch.float64)], 0.5)
    assert float(mixed) == 5.0


def test_emlp_takes_no_rpp_only_arguments():
    """EMLP has no free path: it refuses basic_prior_var instead of ignoring it; RPPEMLP passes its
    value to every RPP layer."""
    from rpp.groups import O
    from rpp.nn import EMLP, RPPEMLP, RPPGatedNonlinearity, RPPLinear

    G = O(3)
    with pytest.raises(TypeError, match="basic_prior_var"):
        EMLP((2 * V)(G), V(G), G, ch=8, num_layers=1, basic_prior_var=1.0)
    m = RPPEMLP((2 * V)(G), V(G), G, ch=8, num_layers=1, basic_prior_var=0.25)
    layers = [x for x in m.modules() if isinstance(x, (RPPLinear, RPPGatedNonlinearity))]
    assert layers and {x.basic_prior_var for x in layers} == {0.25}


def test_free_fractions_cover_rpp_convolutions():
    """``free_fractions`` reports |linear| / (|conv| + |linear|) for an RPPConv with both paths, and
    nothing for a single-path one."""
    from rpp.nn import RPPConv, free_fractions

    both = RPPConv(1, 4, 3, image_size=4)
    a, b = float(both.conv.weight.detach().norm()), float(both.linear.weight.detach().norm())
    assert free_fractions(torch.nn.Sequential(both)) == {"0": pytest.approx(b / (a + b))}
    assert free_fractions(torch.nn.Sequential(RPPConv(1, 4, 3, image_size=4, linear=False))) == {}


def test_free_fractions_of_a_layer_shrunk_to_zero_are_zero_not_nan():
    """A run whose priors shrink a layer's both paths to exactly zero (the windy prior sweep at equivariant
    variance 1, free variance 1e-5, collapses to a constant energy) has an equivariant layer, not a failed
    metric; NaN weights still give NaN."""
    from rpp.nn import free_fractions
    from rpp.nn.diagnostics import free_share
    from rpp.rl.networks import free_fraction

    G = O(3)
    m = RPPEMLP((2 * V)(G), V(G), G, ch=8, num_layers=1)
    with torch.no_grad():
        for p in m.parameters():
            p.zero_()
    fr = free_fractions(m)
    assert fr and set(fr.values()) == {0.0}
    assert free_fraction(m) == 0.0
    assert free_share(0.0, 0.0) == 0.0 and free_share(1.0, 3.0) == 0.25
    assert free_share(float("nan"), 1.0) != free_share(float("nan"), 1.0)  # NaN
    with torch.no_grad():
        next(p for n, p in m.named_parameters() if n.endswith("weight_basic")).fill_(float("nan"))
    assert any(v != v for v in free_fractions(m).values())


def test_zeroed_restores_parameters_bit_for_bit_even_on_error():
    """rpp.nn.zeroed: the given parameters read 0 inside the block (the model's output changes), the
    others are untouched, and all are restored exactly afterwards, also when the block raises."""
    import pytest
    import torch

    from rpp.nn import zeroed

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2))
    x = torch.randn(5, 4)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    y = net(x)
    with zeroed([net[2].weight, None, net[2].bias]):
        assert torch.count_nonzero(net[2].weight) == 0 and torch.count_nonzero(net[2].bias) == 0
        assert torch.equal(net[0].weight, before["0.weight"])
        assert torch.count_nonzero(net(x)) == 0
    with pytest.raises(RuntimeError, match="inside"):
        with zeroed(net.parameters()):
            raise RuntimeError("inside")
    for k, v in net.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert torch.equal(net(x), y) and all(p.requires_grad for p in net.parameters())
