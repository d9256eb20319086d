"""rpp.optim.ProjectedAdam against the original code's parametrisation written out: a full matrix ``w``
used through its projection ``P w`` (emlp's / rpp/flax.py's Linear), trained by torch's Adam or objax's,
over a zoo of groups; and against Adam on the coefficients, from which it must differ."""
from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from rpp.groups import SO, S, Z
from rpp.nn import RPPEMLP, EquivariantLinear, RPPLinear
from rpp.optim import ObjaxAdam, ProjectedAdam, projected_bases
from rpp.reps import Scalar, V
from rpp.rl import symmetries

REPS = {
    # (rep_in, rep_out): orbit bases (signed permutations) and a continuous group's dense basis
    "walker2d_Z2": lambda: (symmetries.get("Walker2d-v5").state_rep, symmetries.get("Walker2d-v5").action_rep),
    "S3_perm": lambda: ((2 * V + Scalar)(S(3)), (V + 2 * Scalar)(S(3))),
    "SO2_tensors": lambda: ((3 * V + V ** 2 + Scalar)(SO(2)), (2 * V + V ** 2)(SO(2))),
    "Z4_rot": lambda: ((2 * V)(Z(4)), (V + Scalar)(Z(4))),
}


class OriginalLinear(nn.Module):
    """emlp's Linear as the original code holds it: full ``w`` and ``b``, used as ``P w`` and ``P b``."""

    def __init__(self, layer: EquivariantLinear) -> None:
        super().__init__()
        self.layer = layer
        self.w = nn.Parameter(layer.equivariant_weight().detach().clone())
        self.b = nn.Parameter(layer.equivariant_bias().detach().clone())
        self.w_basic = nn.Parameter(layer.weight_basic.detach().clone()) if isinstance(layer, RPPLinear) else None

    def weight(self) -> torch.Tensor:
        w = self.layer.weight_basis.projector(self.w)
        return w if self.w_basic is None else w + self.w_basic

    def bias(self) -> torch.Tensor:
        b = self.layer.bias_basis.projector(self.b)
        return b if self.w_basic is None else b + self.layer.bias_basic.detach()


def _train(weight, bias, opt, data, steps=30):
    x, y = data
    path = []
    for _ in range(steps):
        opt.zero_grad()
        loss = ((x @ weight().t() + bias() - y) ** 2).mean()
        loss.backward()
        opt.step()
        path.append(weight().detach().clone())
    return torch.stack(path)


def _pair(name, rpp, dtype):
    torch.manual_seed(0)
    rep_in, rep_out = REPS[name]()
    cls = RPPLinear if rpp else EquivariantLinear
    layer = cls(rep_in, rep_out, dtype=dtype)
    if rpp:  # the free bias stays fixed on both sides (only its weight is compared)
        layer.bias_basic.requires_grad_(False)
    original = OriginalLinear(layer)
    g = torch.Generator().manual_seed(1)
    x = torch.randn(64, rep_in.size(), generator=g, dtype=dtype)
    y = torch.randn(64, rep_out.size(), generator=g, dtype=dtype)
    return layer, original, (x, y)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("form", ["torch", "objax"])
@pytest.mark.parametrize("rpp", [False, True])
@pytest.mark.parametrize("name", sorted(REPS))
def test_follows_adam_on_the_projected_full_matrix(name, rpp, form, dtype):
    layer, original, data = _pair(name, rpp, dtype)
    base = torch.optim.Adam if form == "torch" else ObjaxAdam
    lr = 1e-2
    ref = _train(original.weight, original.bias, base([p for p in original.parameters() if p.requires_grad], lr=lr),
                 data)
    ours = _train(layer.weight, layer.bias,
                  ProjectedAdam([p for p in layer.parameters() if p.requires_grad], projected_bases(layer), lr=lr,
                                objax=form == "objax"), data)
    tol = 1e-10 if dtype == torch.float64 else 1e-4
    torch.testing.assert_close(ours, ref, rtol=tol, atol=tol)
    assert (ref[-1] - ref[0]).abs().max() > 10 * lr  # it moved


@pytest.mark.parametrize("name", ["walker2d_Z2", "S3_perm", "Z4_rot"])
def test_differs_from_adam_on_the_coefficients_where_entries_are_tied(name):
    """The check above can fail: with orbits of k > 1 tied entries, Adam on the coefficients moves
    those entries about lr / sqrt(k) a step, not lr (entries in orbits of one move alike)."""
    layer, original, data = _pair(name, False, torch.float64)
    ref = _train(original.weight, original.bias, torch.optim.Adam(original.parameters(), lr=1e-3), data, steps=5)
    coeff = _train(layer.weight, layer.bias, torch.optim.Adam(layer.parameters(), lr=1e-3), data, steps=5)
    moved_ref = (ref[-1] - ref[0]).abs()
    moved_coeff = (coeff[-1] - coeff[0]).abs()
    assert moved_coeff.sum() < 0.9 * moved_ref.sum()
    assert (coeff - ref).abs().max() > 0.1 * moved_ref.max()


def test_projected_bases_are_the_linear_layers_coefficients():
    sym = symmetries.get("Hopper-v5")
    net = RPPEMLP(sym.state_rep, sym.action_rep, sym.group, ch=sym.middle_rep, num_layers=2)
    bases = projected_bases(net)
    linears = [m for m in net.modules() if isinstance(m, EquivariantLinear)]
    assert len(linears) == 3
    # (the output layer has no bias coefficients: Hopper's actions are pseudoscalars, no invariants)
    assert set(map(id, bases)) == {id(p) for m in linears for p in (m.weight_coeff, m.bias_coeff) if p.numel()}
    assert all(bases[m.weight_coeff] is m.weight_basis for m in linears)
    # the free paths and the bilinear layers' weights are plain parameters in the original too
    others = {id(p) for p in net.parameters()} - set(map(id, bases))
    assert others and all("coeff" not in n for n, p in net.named_parameters() if id(p) in others and p.numel())


def test_state_dict_round_trip_continues_exactly():
    layer, _, data = _pair("S3_perm", True, torch.float64)
    params = [p for p in layer.parameters() if p.requires_grad]
    opt = ProjectedAdam(params, projected_bases(layer), lr=1e-2)
    _train(layer.weight, layer.bias, opt, data, steps=3)
    saved = copy.deepcopy((layer.state_dict(), opt.state_dict()))  # (state_dict() holds references)
    straight = _train(layer.weight, layer.bias, opt, data, steps=4)
    layer.load_state_dict(saved[0])
    again = ProjectedAdam(params, projected_bases(layer), lr=1e-2)
    again.load_state_dict(saved[1])
    assert again.state[layer.weight_coeff]["exp_avg"].shape == (layer.out_features, layer.in_features)
    torch.testing.assert_close(_train(layer.weight, layer.bias, again, data, steps=4), straight, rtol=0, atol=0)


def test_rejects_bad_settings():
    p = nn.Parameter(torch.zeros(2))
    with pytest.raises(ValueError, match="invalid ProjectedAdam"):
        ProjectedAdam([p], {}, lr=-1.0)
    with pytest.raises(ValueError, match="invalid ProjectedAdam"):
        ProjectedAdam([p], {}, betas=(1.0, 0.9))


def test_experiments_build_it_from_the_model():
    from rpp.experiments import get
    from rpp.experiments.training import make_optimizer

    layer, _, _ = _pair("SO2_tensors", True, torch.float32)
    for name, objax in (("adam_dense", False), ("objax_adam_dense", True)):
        for exp in ("windy_pendulum", "inertia", "uci", "mujoco_transition"):
            get(exp).params["optimizer"].check("optimizer", name)
        opt = make_optimizer(layer.parameters(), {"lr": 1e-3, "optimizer": name}, layer)
        assert type(opt) is ProjectedAdam and opt.objax is objax
        assert set(map(id, opt.bases)) == {id(layer.weight_coeff), id(layer.bias_coeff)}
    with pytest.raises(ValueError, match="needs the model"):
        make_optimizer(layer.parameters(), {"lr": 1e-3, "optimizer": "adam_dense"})


def test_windy_pendulum_emlp_trains_with_it(tmp_path):
    """(Under objax's Adam the two forms coincide while the gradients sit far below sqrt(eps), as in
    these three tiny epochs: the update is then plain gradient descent, the same in any orthonormal basis.
    torch's Adam tells them apart from the first step.)"""
    import numpy as np

    from rpp.experiments import PrintLogger, get

    exp = get("windy_pendulum")
    tiny = {"model": "emlp", "epochs": 3, "ch": 16, "num_layers": 2, "n_train": 32, "n_test": 32,
            "batch_size": 16, "eval_every": 3, "checkpoint_every": 0, "method": "rk4", "seed": 0}
    outs = {o: exp.run(exp.validate({**tiny, "optimizer": o}), PrintLogger(tmp_path / o, every=10**9))
            for o in ("adam", "adam_dense", "objax_adam_dense")}
    assert all(np.isfinite(v["test_mse"]) for v in outs.values())
    assert outs["adam"]["test_mse"] != outs["adam_dense"]["test_mse"]
