"""rpp.nn.stacked: k EMLPs evaluated as one batched network give each network's own outputs and
gradients (to rounding), over a zoo of groups and both precisions, and fall back where they must."""

import pytest
import torch

from rpp.groups import D, O, S, SO
from rpp.nn import EMLP, RPPEMLP, HomBasis, frozen_weights, kernels
from rpp.nn import stacked_forward
from rpp.reps import Scalar, T, V

from zoo import PAPER

CASES = {
    **PAPER,
    "S5_perm": (S(5), V + Scalar, T(2)),   # permutation reps: self-gated nonlinearities
    "SO2_gated": (SO(2), 2 * V, V + Scalar),   # scalar gates on non-scalar components
    "D4": (D(4), V, Scalar),
}
TOL = {torch.float64: 1e-10, torch.float32: 2e-5}


def _models(case, cls, dtype, k=2, ch=24, seed=0):
    G, rep_in, rep_out = CASES[case]
    torch.manual_seed(seed)
    models = [cls(rep_in, rep_out, G, ch=ch, num_layers=2, dtype=dtype) for _ in range(k)]
    with torch.no_grad():  # free paths and biases away from their (small, shared) starting values
        for m in models:
            for p in m.parameters():
                p.add_(0.1 * torch.randn_like(p))
    return models, int(models[0].rep_in.size())


def _close(a, b, dtype):
    scale = max(1.0, float(b.detach().abs().max())) if b.numel() else 1.0
    torch.testing.assert_close(a, b, rtol=TOL[dtype], atol=TOL[dtype] * scale)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32], ids=str)
@pytest.mark.parametrize("cls", [EMLP, RPPEMLP], ids=lambda c: c.__name__)
@pytest.mark.parametrize("case", sorted(CASES))
def test_stacked_matches_each_model(case, cls, dtype):
    models, n = _models(case, cls, dtype)
    x = torch.randn(5, 3, n, dtype=dtype, requires_grad=True)
    params = [x] + [p for m in models for p in m.parameters()]
    ref = torch.stack([m(x) for m in models])
    out = stacked_forward(models, x)
    assert out.shape == ref.shape == (2, 5, 3, int(models[0].rep_out.size()))
    _close(out, ref, dtype)
    g = torch.randn_like(ref)
    grad = lambda y: torch.autograd.grad(y, params, g, allow_unused=True, materialize_grads=True)  # noqa: E731
    for a, b in zip(grad(out), grad(ref)):
        _close(a, b, dtype)
    with torch.no_grad():
        _close(stacked_forward(models, x), ref, dtype)


def test_stacked_second_derivatives():
    """Differentiable twice (the bilinear layers' batched forms are their own derivatives)."""
    models, n = _models("pendulum", RPPEMLP, torch.float64, ch=12)
    x = torch.randn(4, n, dtype=torch.float64, requires_grad=True)
    params = [p for m in models for p in m.parameters()]

    def run(fn):
        (gx,) = torch.autograd.grad(fn(x).sum(), x, create_graph=True)
        return torch.autograd.grad(gx.sin().sum(), [x] + params, allow_unused=True, materialize_grads=True)

    for a, b in zip(run(lambda z: stacked_forward(models, z)),
                    run(lambda z: torch.stack([m(z) for m in models]))):
        _close(a, b, torch.float64)
    assert torch.autograd.gradgradcheck(lambda z: stacked_forward(models, z), (x[:2].detach().requires_grad_(),))


def test_three_models_and_one():
    models, n = _models("inertia", RPPEMLP, torch.float64, k=3)
    x = torch.randn(6, n, dtype=torch.float64)
    _close(stacked_forward(models, x), torch.stack([m(x) for m in models]), torch.float64)
    _close(stacked_forward(models[:1], x), models[0](x)[None], torch.float64)


def test_fallbacks_give_the_same_values(monkeypatch):
    models, n = _models("mujoco_Hopper", RPPEMLP, torch.float64)
    x = torch.randn(7, n, dtype=torch.float64, requires_grad=True)
    ref = torch.stack([m(x) for m in models])
    with torch.no_grad(), frozen_weights():  # the models' own frozen plans
        _close(stacked_forward(models, x), ref, torch.float64)
    monkeypatch.setenv("RPP_NO_KERNELS", "1")  # bilinear layers one model at a time, plain torch ops
    assert not kernels.available(x)
    out = stacked_forward(models, x)
    _close(out, ref, torch.float64)
    params = [p for m in models for p in m.parameters()]
    grad = lambda y: torch.autograd.grad(y.sum(), params, allow_unused=True, materialize_grads=True)  # noqa: E731
    for a, b in zip(grad(out), grad(ref)):
        _close(a, b, torch.float64)


def test_different_architectures_are_refused():
    G, rep_in, rep_out = CASES["inertia"]
    a = RPPEMLP(rep_in, rep_out, G, ch=24, num_layers=2)
    with pytest.raises(ValueError, match="differ in architecture"):
        stacked_forward([a, RPPEMLP(rep_in, rep_out, G, ch=32, num_layers=2)], torch.randn(2, 20))
    with pytest.raises(ValueError, match="differ in architecture"):
        stacked_forward([a, EMLP(rep_in, rep_out, G, ch=24, num_layers=2)], torch.randn(2, 20))
    with pytest.raises(ValueError, match="at least one"):
        stacked_forward([], torch.randn(2, 20))


@pytest.mark.parametrize("layout", ["one_to_one", "sparse", "grid", "dense"])
def test_assemble_many_matches_assemble(layout, monkeypatch):
    if layout == "sparse":
        monkeypatch.setattr(HomBasis, "use_one_to_one", False)
    if layout in ("grid", "dense"):
        monkeypatch.setattr(HomBasis, "max_sparse_nnz", 0)
    if layout == "dense":
        monkeypatch.setattr(HomBasis, "use_grid", False)
    G = S(4) if layout == "one_to_one" else O(3)
    rep_in, rep_out = (V + Scalar)(G), (T(2) + V)(G)
    for hb in (HomBasis(rep_out, rep_in, dtype=torch.float64), HomBasis(rep_out, None, dtype=torch.float64)):
        assert hb._one_to_one == (layout == "one_to_one")
        assert hb._sparse == (layout in ("one_to_one", "sparse"))
        flat = torch.randn(3, hb.dim, dtype=torch.float64)
        torch.testing.assert_close(hb.assemble_many(flat), torch.stack([hb.assemble(c) for c in flat]))
