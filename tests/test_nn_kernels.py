"""The fused bilinear loops (rpp.nn.kernels): exact derivatives to second order, same results as the
plain torch path, and a clean fallback when they cannot be built."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from rpp.groups import O, S, SO, O2eR3
from rpp.nn import BiLinear, EMLPH, kernels
from rpp.nn.gated import gated
from rpp.reps import V, uniform_rep

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not kernels.available(torch.zeros(1)), reason="no C compiler for the fused loops")

CASES = [(O2eR3(), 20, 1), (O(3), 30, None), (SO(3), 24, 2), (S(4), 16, 1)]


@pytest.mark.parametrize("G,ch,rank", CASES, ids=lambda c: str(c))
def test_fused_bilinear_gradcheck_and_gradgradcheck(G, ch, rank):
    rep = gated(uniform_rep(ch, G))
    torch.manual_seed(0)
    bl = BiLinear(rep, rep, G, rank=rank, dtype=torch.float64)
    assert bl.paths
    x = torch.randn(rep.size(), 3, dtype=torch.float64, requires_grad=True)

    def f(x, wi, wo):
        return bl.forward_t(x)

    args = (x, bl.weight_in, bl.weight_out)
    assert torch.autograd.gradcheck(f, args)
    assert torch.autograd.gradgradcheck(f, args)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
@pytest.mark.parametrize("G,ch,rank", CASES, ids=lambda c: str(c))
def test_fused_matches_plain_ops_to_second_order(G, ch, rank, dtype, tol):
    """forward, input gradient and the Hamiltonian-style second derivative (d/dparams of a
    function of the input gradient) agree between the fused loops and plain torch ops."""
    rep = gated(uniform_rep(ch, G))
    torch.manual_seed(1)
    bl = BiLinear(rep, rep, G, rank=rank, dtype=dtype)
    x = torch.randn(rep.size(), 7, dtype=dtype, requires_grad=True)
    v = torch.randn(rep.size(), 7, dtype=dtype)
    results = []
    for fn in (bl.forward_t, bl._forward_autograd):
        y = fn(x)
        (gx,) = torch.autograd.grad(y, x, v, create_graph=True)
        second = torch.autograd.grad(gx.sin().sum(), [x, bl.weight_in, bl.weight_out])
        results.append([y, gx, *second])
    for a, b in zip(*results):
        scale = max(1.0, float(b.detach().abs().max()))
        torch.testing.assert_close(a, b, rtol=tol, atol=tol * scale)


def test_hnn_training_step_same_with_and_without_kernels(monkeypatch):
    G = O2eR3()
    torch.manual_seed(0)
    model = EMLPH(4 * V, None, G, ch=32, num_layers=2, dtype=torch.float64)
    z = torch.randn(16, 12, dtype=torch.float64)
    grads = []
    for off in ("", "1"):
        monkeypatch.setenv("RPP_NO_KERNELS", off) if off else monkeypatch.delenv("RPP_NO_KERNELS", raising=False)
        assert kernels.available(z) is (not off)
        model.zero_grad()
        model.dynamics(z, create_graph=True).pow(2).mean().backward()
        grads.append(torch.cat([(torch.zeros_like(p) if p.grad is None else p.grad).reshape(-1)
                                for p in model.parameters()]))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-10, atol=1e-12)


def test_without_a_compiler_falls_back_with_one_warning(tmp_path):
    code = (
        "import warnings, torch\n"
        "warnings.simplefilter('always')\n"
        "from rpp.groups import O\n"
        "from rpp.nn import BiLinear, kernels\n"
        "from rpp.nn.gated import gated\n"
        "from rpp.reps import uniform_rep\n"
        "rep = gated(uniform_rep(20, O(3)))\n"
        "bl = BiLinear(rep, rep, O(3))\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    y = bl(torch.randn(4, rep.size()))\n"
        "    y2 = bl(torch.randn(4, rep.size()))\n"
        "msgs = [str(x.message) for x in w if 'fused bilinear kernels unavailable' in str(x.message)]\n"
        "assert len(msgs) == 1, msgs\n"
        "assert not kernels.available(torch.zeros(1))\n"
        "print('ok', tuple(y.shape))\n"
    )
    env = dict(os.environ, RPP_CACHE_DIR=str(tmp_path), CC=str(tmp_path / "no-such-cc"), PATH="/nonexistent")
    env.pop("RPP_NO_KERNELS", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "ok (4, " in out.stdout
    assert not list((tmp_path / "kernels").glob("*.so")) if (tmp_path / "kernels").exists() else True


def test_kernels_are_built_once_into_the_cache(tmp_path):
    code = "import torch\nfrom rpp.nn import kernels\nprint(kernels.available(torch.zeros(1)))\n"
    env = dict(os.environ, RPP_CACHE_DIR=str(tmp_path))
    env.pop("RPP_NO_KERNELS", None)
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                             timeout=120)
        assert out.stdout.strip() == "True", out.stderr
    libs = list((tmp_path / "kernels").glob("bilinear-*.so"))
    assert len(libs) == 1
    assert not list((tmp_path / "kernels").glob("*.tmp"))


def test_block_matmul_is_its_own_derivative():
    from rpp.nn import trilinear

    # two blocks of copies of a 3-dim and a 1-dim rep, a gap in the output, batch 4
    form = trilinear.BlockMatmul([(0, 2, 3, 3, 0, 0), (6, 4, 2, 1, 9, 8)], in_size=11, out_size=13)
    torch.manual_seed(0)
    w = torch.randn(14, dtype=torch.float64, requires_grad=True)
    x = torch.randn(11, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda w, x: trilinear.apply(form, w, x), (w, x))
    assert torch.autograd.gradgradcheck(lambda w, x: trilinear.apply(form, w, x), (w, x))
    y = trilinear.apply(form, w, x)
    ref = torch.zeros(13, 4, dtype=torch.float64)
    ref[0:6] = (w[:6].view(2, 3) @ x[0:9].reshape(3, 12)).reshape(6, 4)
    ref[8:12] = w[6:].view(4, 2) @ x[9:11]
    torch.testing.assert_close(y, ref)
    dense = form.dense(w.detach())  # block k as W_k (x) I_d, zeros elsewhere: the same map
    kron = torch.zeros(13, 11, dtype=torch.float64)
    kron[0:6, 0:9] = torch.kron(w.detach()[:6].view(2, 3), torch.eye(3, dtype=torch.float64))
    kron[8:12, 9:11] = w.detach()[6:].view(4, 2)
    assert torch.equal(dense, kron)
    torch.testing.assert_close(dense @ x.detach(), ref.detach())
    with pytest.raises(ValueError, match="overlap"):
        trilinear.BlockMatmul([(0, 1, 2, 1, 0, 0), (2, 1, 2, 1, 1, 1)], in_size=4, out_size=2)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("k", [None, 1, 3])
@pytest.mark.parametrize("kernel", [True, False])
def test_block_matmul_slots_match_the_dense_map(monkeypatch, dtype, k, kernel):
    """Each slot (y = W x, gx = W^T g, gw = g x^T per block), one map or k stacked (k = 1 too), through the C
    kernel and through the torch loops it replaced, equals the dense map's products; rows no block reaches
    stay zero. Batch 13: the kernels' 4-way and 8-way loops end in a remainder."""
    from rpp.nn import kernels, trilinear

    if kernel and not kernels.available(torch.zeros(1, dtype=dtype)):
        pytest.skip("no C compiler for the fused kernels")
    if not kernel:
        monkeypatch.setenv("RPP_NO_KERNELS", "1")
    # q = 9 (an 8-wide step and a remainder), q = 2, q = 5 with d = 3, and a 10 x 9 block (wider than the
    # C kernel's: torch's loop writes it into the same output); gaps in input and output rows
    form = trilinear.BlockMatmul([(0, 3, 9, 1, 0, 0), (27, 4, 2, 2, 9, 5), (35, 2, 5, 3, 14, 14),
                                  (45, 10, 9, 1, 30, 21)], in_size=40, out_size=32)
    assert not form.in_covered and not form.out_covered and len(form._wide) == 1
    g_ = torch.Generator().manual_seed(0)
    n = 1 if k is None else k
    w = torch.randn(n, form.numel, generator=g_, dtype=dtype)
    x = torch.randn(n, 40, 13, generator=g_, dtype=dtype)
    g = torch.randn(n, 32, 13, generator=g_, dtype=dtype)
    dense = torch.stack([form.dense(wi) for wi in w])
    y, gx = dense @ x, dense.transpose(1, 2) @ g
    # gw: the gradient of <g, W x> in the flat weights, through the dense map's gather
    wr = w.clone().requires_grad_(True)
    gw = torch.autograd.grad((torch.stack([form.dense(wi) for wi in wr]) @ x * g).sum(), wr)[0]
    one = (lambda t: t[0]) if k is None else (lambda t: t)
    tol = {"rtol": 1e-5, "atol": 1e-5} if dtype == torch.float32 else {"rtol": 1e-12, "atol": 1e-12}
    torch.testing.assert_close(form.compute("out", one(w), one(x), None), one(y), **tol)
    torch.testing.assert_close(form.compute("b", one(w), None, one(g)), one(gx), **tol)
    torch.testing.assert_close(form.compute("a", None, one(x), one(g)), one(gw), **tol)
    assert (form.compute("out", one(w), one(x), None)[..., [3, 4, 13, 20, 31], :] == 0).all()  # rows no block writes
    assert (form.compute("b", one(w), None, one(g))[..., [13, 29, 39], :] == 0).all()  # input rows no block reads


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_block_matmul_avx2_and_portable_variants_agree(monkeypatch, dtype):
    """The library holds a portable and (where it compiled) an AVX2 + FMA build of the block products;
    only one runs on a given CPU, so the other is checked here against it."""
    from rpp.nn import kernels, trilinear

    if not kernels.available(torch.zeros(1, dtype=dtype)):
        pytest.skip("no C compiler for the fused kernels")
    lib = kernels._lib
    if not hasattr(lib, "bm_map_f32_avx2") or torch.backends.cpu.get_cpu_capability() not in ("AVX2", "AVX512"):
        pytest.skip("no AVX2 variant built, or a CPU without AVX2 (calling it would fault)")
    form = trilinear.BlockMatmul([(0, 3, 9, 1, 0, 0), (27, 4, 2, 2, 9, 5), (35, 2, 5, 3, 14, 14)],
                                 in_size=30, out_size=21)
    g_ = torch.Generator().manual_seed(1)
    w, x, g = (torch.randn(*s, generator=g_, dtype=dtype) for s in ((2, form.numel), (2, 30, 37), (2, 21, 37)))
    suf = "f32" if dtype == torch.float32 else "f64"
    results = []
    for variant in ("", "_avx2"):
        for name in ("map", "w"):
            monkeypatch.setattr(lib, f"block_{name}_{suf}", getattr(lib, f"bm_{name}_{suf}{variant}"))
        results.append([form.compute("out", w, x, None), form.compute("b", w, None, g), form.compute("a", None, x, g)])
    tol = {"rtol": 1e-5, "atol": 1e-5} if dtype == torch.float32 else {"rtol": 1e-12, "atol": 1e-12}
    for a, b in zip(*results):
        torch.testing.assert_close(a, b, **tol)


def test_block_matmul_reads_views_with_a_storage_offset():
    from rpp.nn import trilinear

    form = trilinear.BlockMatmul([(0, 2, 3, 3, 0, 0), (6, 4, 2, 1, 9, 8)], in_size=11, out_size=13)
    torch.manual_seed(0)
    big_w, big_x = torch.randn(20, dtype=torch.float64), torch.randn(15, 4, dtype=torch.float64)
    w, x = big_w[3:17], big_x[2:13]  # contiguous views that do not start their storage
    torch.testing.assert_close(form.compute("out", w, x, None), form.compute("out", w.clone(), x.clone(), None))
    g = torch.randn(16, 4, dtype=torch.float64)[3:]
    torch.testing.assert_close(form.compute("a", None, x, g), form.compute("a", None, x.clone(), g.clone()))
    torch.testing.assert_close(form.compute("b", w, None, g), form.compute("b", w.clone(), None, g.clone()))


def test_parameter_gradients_still_flow_after_moving_the_model(monkeypatch):
    """The fused nodes remember each parameter's gradient node; after .double() (new parameter
    tensors) a step must still produce every gradient, equal to the plain-ops path."""
    G = O2eR3()
    torch.manual_seed(0)
    model = EMLPH(4 * V, None, G, ch=32, num_layers=2)
    z = torch.randn(16, 12)
    model.dynamics(z, create_graph=True).pow(2).mean().backward()
    model = model.double()
    z = z.double()
    grads = []
    for off in ("", "1"):
        monkeypatch.setenv("RPP_NO_KERNELS", off) if off else monkeypatch.delenv("RPP_NO_KERNELS", raising=False)
        model.zero_grad(set_to_none=True)
        model.dynamics(z, create_graph=True).pow(2).mean().backward()
        bl = model.network[0].bilinear
        assert bl.weight_in.grad is not None and bl.weight_out.grad is not None
        grads.append(torch.cat([bl.weight_in.grad, bl.weight_out.grad]))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-10, atol=1e-12)
