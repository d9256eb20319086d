"""rpp.optim.ObjaxAdam against objax's update rule written out in numpy, against torch's Adam where
the two must agree and where they must not, its checkpoint round trip, and the experiments' option."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rpp.experiments import PrintLogger, get
from rpp.optim import ObjaxAdam


def objax_adam_reference(p0, grads, lr, beta1=0.9, beta2=0.999, eps=1e-8):
    """objax.optimizer.Adam.__call__ (objax 1.x), one parameter, float64 numpy."""
    p, m, v = p0.copy(), np.zeros_like(p0), np.zeros_like(p0)
    for step, g in enumerate(grads, start=1):
        lr_t = lr * math.sqrt(1 - beta2 ** step) / (1 - beta1 ** step)
        m += (1 - beta1) * (g - m)
        v += (1 - beta2) * (g ** 2 - v)
        p -= lr_t * m / np.sqrt(v + eps)
    return p


def _run(opt_cls, p0, grads, **kw):
    p = torch.nn.Parameter(torch.tensor(p0))
    opt = opt_cls([p], **kw)
    for g in grads:
        p.grad = torch.tensor(g)
        opt.step()
    return p.detach().numpy()


@pytest.mark.parametrize("scale", [1e-7, 1e-4, 1.0])
def test_matches_objax_update_rule(scale):
    rng = np.random.default_rng(0)
    p0 = rng.standard_normal(7)
    grads = [scale * rng.standard_normal(7) for _ in range(25)]
    ours = _run(ObjaxAdam, p0, grads, lr=3e-3)
    np.testing.assert_allclose(ours, objax_adam_reference(p0, grads, 3e-3), rtol=1e-12, atol=1e-15)


def test_eps_inside_the_root_slows_small_gradients_only():
    rng = np.random.default_rng(1)
    p0 = rng.standard_normal(50)
    direction = rng.choice([-1.0, 1.0], 50) * rng.uniform(0.5, 1.5, 50)  # no component near 0
    for scale, close in ((100.0, True), (1e-6, False)):
        grads = [scale * direction] * 20
        ob = _run(ObjaxAdam, p0, grads, lr=1e-2) - p0
        th = _run(torch.optim.Adam, p0, grads, lr=1e-2) - p0
        if close:  # sqrt(v) >> sqrt(eps): the same steps as torch's Adam
            np.testing.assert_allclose(ob, th, rtol=1e-4)
        else:  # |g| << sqrt(eps) = 1e-4: objax moves ~|g| / 1e-4 as far, torch's Adam a full lr per step
            assert np.abs(ob).max() < 0.05 * np.abs(th).min()
            assert np.abs(th).min() > 0.1


def test_state_dict_round_trip_continues_exactly():
    torch.manual_seed(0)
    w = torch.randn(5, 3, dtype=torch.float64)
    x = torch.randn(16, 5, dtype=torch.float64)

    def train(p, opt, steps):
        for _ in range(steps):
            opt.zero_grad()
            (x @ p).pow(2).mean().backward()
            opt.step()

    a = torch.nn.Parameter(w.clone())
    opt_a = ObjaxAdam([a], lr=1e-2)
    train(a, opt_a, 10)
    b = torch.nn.Parameter(w.clone())
    opt_b = ObjaxAdam([b], lr=1e-2)
    train(b, opt_b, 4)
    saved = {"p": b.detach().clone(), "opt": opt_b.state_dict()}
    c = torch.nn.Parameter(saved["p"])
    opt_c = ObjaxAdam([c], lr=1e-2)
    opt_c.load_state_dict(saved["opt"])
    train(c, opt_c, 6)
    assert torch.equal(a.detach(), c.detach())


def test_rejects_bad_settings():
    p = torch.nn.Parameter(torch.zeros(1))
    for kw in ({"lr": -1.0}, {"eps": -1e-8}, {"betas": (1.0, 0.999)}):
        with pytest.raises(ValueError):
            ObjaxAdam([p], **kw)


@pytest.mark.parametrize("name", ["windy_pendulum", "inertia", "uci", "mujoco_transition"])
def test_experiments_offer_it_without_changing_old_identities(name):
    from rpp.experiments.experiment import ValidationError
    from rpp.experiments.training import make_optimizer

    exp = get(name)
    assert exp.params["optimizer"].default == "adam"
    assert "optimizer" not in exp.identity({"lr": 1e-3, "optimizer": "adam"})  # jobs run before it keep their hashes
    assert exp.identity({"lr": 1e-3, "optimizer": "objax_adam"})["optimizer"] == "objax_adam"
    p = [torch.nn.Parameter(torch.zeros(2))]
    assert type(make_optimizer(p, {"lr": 1e-3, "optimizer": "adam"})) is torch.optim.Adam
    assert type(make_optimizer(p, {"lr": 1e-3, "optimizer": "objax_adam"})) is ObjaxAdam
    with pytest.raises(ValidationError, match="optimizer"):
        exp.params["optimizer"].check("optimizer", "sgd")


def test_windy_pendulum_trains_with_it(tmp_path):
    exp = get("windy_pendulum")
    tiny = {"model": "mlp", "epochs": 3, "ch": 16, "num_layers": 2, "n_train": 32, "n_test": 32,
            "batch_size": 16, "eval_every": 3, "checkpoint_every": 0, "method": "rk4", "seed": 0}
    outs = {o: exp.run(exp.validate({**tiny, "optimizer": o}), PrintLogger(tmp_path / o, every=10**9))
            for o in ("adam", "objax_adam")}
    assert all(np.isfinite(v["test_mse"]) for v in outs.values())
    assert outs["adam"]["test_mse"] != outs["objax_adam"]["test_mse"]
