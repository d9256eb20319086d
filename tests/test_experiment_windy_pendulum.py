"""The windy double spring pendulum: its physics (gradient, energy conservation, which symmetry the
wind breaks), a resumed run equal to an uninterrupted one, and models that learn."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from rpp.experiments import PrintLogger, get
from rpp.experiments.windy_pendulum import energy, energy_grad, make_chunks
from rpp.groups import O2eR3
from rpp.reps import V

TINY = {"model": "emlp", "epochs": 4, "ch": 16, "num_layers": 2, "n_train": 32, "n_test": 32,
        "batch_size": 16, "eval_every": 2, "checkpoint_every": 1, "method": "rk4"}


def _states(n=20, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, 12))
    z[:, 2] -= 1.5
    z[:, 5] -= 3.0
    return z


@pytest.mark.parametrize("wind", [0.0, 0.01])
def test_energy_gradient_matches_finite_differences(wind):
    z = _states()
    eps = 1e-6
    num = np.stack([(energy(z + eps * e, wind) - energy(z - eps * e, wind)) / (2 * eps) for e in np.eye(12)], 1)
    np.testing.assert_allclose(energy_grad(z, wind), num, rtol=1e-6, atol=1e-6)


def test_chunks_conserve_energy_and_depend_on_seed_only():
    ch = make_chunks(30, seed=0, wind_scale=0.01)
    assert ch.shape == (30, 5, 12)
    e = energy(ch.reshape(-1, 12), 0.01).reshape(30, 5)
    assert np.abs(e - e[:, :1]).max() < 1e-6
    np.testing.assert_array_equal(ch, make_chunks(30, seed=0, wind_scale=0.01))
    assert not np.array_equal(ch, make_chunks(30, seed=1, wind_scale=0.01))


def test_the_wind_is_what_breaks_the_symmetry():
    """Without wind the energy is invariant under O(2) about z (acting on z as 4 V of O2eR3, EMLP's
    input rep); the wind changes it under rotations, by about the wind's size."""
    G = O2eR3()
    rho = [torch.as_tensor((4 * V)(G).rho(g), dtype=torch.float64).numpy() for g in G.samples(5, generator=0)]
    z = _states()
    for r in rho:
        np.testing.assert_allclose(energy(z @ r.T, 0.0), energy(z, 0.0), rtol=1e-10, atol=1e-10)
    worst = max(np.abs(energy(z @ r.T, 0.01) - energy(z, 0.01)).max() for r in rho)
    assert 1e-3 < worst < 1.0


def test_resumed_run_equals_uninterrupted(tmp_path):
    exp = get("windy_pendulum")
    cfg = exp.validate({**TINY, "seed": 1})
    full = exp.run(dict(cfg), PrintLogger(tmp_path / "full", every=10**9))

    class StopAfter(PrintLogger):
        def should_stop(self):
            return sum("train_mse" in s for _, s in self.history) >= 5  # in epoch 3, after epoch 2's checkpoint

    first = StopAfter(tmp_path / "resumed", every=10**9)
    assert exp.run(dict(cfg), first) == {}
    second = PrintLogger(tmp_path / "resumed", every=10**9)
    resumed = exp.run(dict(cfg), second)
    assert resumed["test_mse"] == full["test_mse"]
    assert min(s for s, _ in second.history) >= 4  # it did not start over


def test_models_learn_the_dynamics(tmp_path):
    """A real check, at toy size: every model's rollout MSE falls well below its untrained value."""
    exp = get("windy_pendulum")
    for model in ("mlp", "emlp", "rpp"):
        cfg = exp.validate({**TINY, "model": model, "epochs": 30, "n_train": 64, "batch_size": 32,
                            "checkpoint_every": 0, "eval_every": 30, "ch": 32, "lr": 5e-3, "seed": 0})
        untrained = exp.validate({**cfg, "epochs": 1, "lr": 0.0})
        before = exp.run(untrained, PrintLogger(tmp_path / f"{model}0", every=10**9))["test_mse"]
        after = exp.run(cfg, PrintLogger(tmp_path / model, every=10**9))["test_mse"]
        assert after < 0.5 * before, (model, before, after)


def test_original_protocol_data_is_the_exact_flow_up_to_its_solver_error():
    """The original's targets: dopri5 at rtol 1e-4 in float32. Same initial states and chunks as the
    exact (1e-9) data for the same seed, within that solver's error, and not identical to it."""
    from rpp.experiments.windy_pendulum import make_pool_original

    a, b = make_pool_original(200, 3, 0.01), make_chunks(200, 3, 0.01)
    assert a.shape == b.shape == (200, 5, 12) and a.dtype == np.float32
    err = float(((a - b) ** 2).mean())
    assert 0 < err < 1e-5, err  # measured 3e-7: far below every model's MSE (1e-4 and up)


def test_original_protocol_splits_one_pool_and_reports_val(tmp_path):
    """protocol original: one shared pool split per seed (train / val / test disjoint), the models as
    the original runner built them (full bilinear layers decayed in RPP, xavier MLPs), and the val
    split reported beside the test split."""
    from rpp.experiments.models import build_model
    from rpp.groups import O2eR3
    from rpp.reps import Scalar

    exp = get("windy_pendulum")
    cfg = exp.validate({**TINY, "model": "rpp", "protocol": "original", "epochs": 1, "num_layers": 1,
                        "checkpoint_every": 0, "equiv_prior_var": 100.0, "basic_prior_var": 10.0})
    out = exp.run(cfg, PrintLogger(tmp_path / "o", every=10**9))
    assert set(out) >= {"val_mse", "test_mse"} and out["val_mse"] != out["test_mse"]
    assert "val_mse" not in exp.run(exp.validate({**TINY, "epochs": 1, "checkpoint_every": 0}),
                                    PrintLogger(tmp_path / "ours", every=10**9))
    G = O2eR3()
    m = build_model("rpp", (4 * V)(G), Scalar(G), G,
                    {**cfg, "bilinear_rank": 0, "bilinear_prior_var": 100.0}, hamiltonian=True)
    bl = m.network[0].bilinear
    assert bl.rank is None and bl.prior_var == 100.0
    penalty = float(bl.own_prior_penalty().detach())
    assert penalty == pytest.approx(sum(float((p.detach() ** 2).sum()) for p in bl.parameters()) / 200.0)
    mlp = build_model("mlp", (4 * V)(G), Scalar(G), G, {**cfg, "mlp_init": "xavier"}, hamiltonian=True)
    lin = [mod for mod in mlp.modules() if isinstance(mod, torch.nn.Linear)]
    assert all(float(mod.bias.detach().abs().max()) == 0 for mod in lin)


def test_misspecified_groups_run(tmp_path):
    """Figure 2a's misspecified models: the pendulum with SO(3) (grids/paper/symmetry_pendulum.yaml)
    and inertia with SL(3) (symmetry_inertia.yaml), at toy size; the SL(3) model's equivariance error
    is measured under SO(3) and is finite."""
    exp = get("windy_pendulum")
    out = exp.run(exp.validate({**TINY, "group": "SO3", "wind_scale": 0.0, "epochs": 1, "checkpoint_every": 0}),
                  PrintLogger(tmp_path / "p", every=10**9))
    assert np.isfinite(out["test_mse"])
    inertia = get("inertia")
    cfg = inertia.validate({"group": "SL3", "dataset": "inertia", "model": "rpp", "ch": 32, "num_layers": 1,
                            "epochs": 1, "n_train": 64, "n_test": 64, "batch_size": 32, "checkpoint_every": 0})
    res = inertia.run(cfg, PrintLogger(tmp_path / "i", every=10**9))
    assert np.isfinite(res["test_mse"]) and 0 <= res["equivariance_error"] < 1


def test_paper_symmetry_grids_expand_as_documented():
    from jobs.grid import load_specs

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    for name, groups in (("symmetry_pendulum", {"O2eR3", "SO3"}), ("symmetry_inertia", {"O3", "SL3"})):
        specs = load_specs(root / f"grids/paper/{name}.yaml")
        assert len(specs) == 60 and {s.config["group"] for s in specs} == groups
        rpp_mis = [s for s in specs if s.config["model"] == "rpp" and s.config["group"] in ("SO3", "SL3")]
        assert {s.config["equiv_prior_var"] for s in rpp_mis} == {100.0 if name == "symmetry_pendulum" else 50.0}


def test_baseline_prior_var_decays_every_mlp_and_emlp_parameter(tmp_path):
    """``baseline_prior_var`` (the original's loss before 4018c0c, which decayed every parameter not
    named *_basic): the MLP's and EMLP's penalty is ``|theta|^2 / (2 var)`` over all their parameters,
    bilinear weights and biases included; RPP's priors stay its own; the default leaves them flat and
    keeps the job identities of the grids run before it; the grid testing it expands as documented."""
    from jobs.grid import load_specs
    from rpp.experiments.models import build_model
    from rpp.reps import Scalar

    exp = get("windy_pendulum")
    G = O2eR3()
    for name in ("mlp", "emlp"):
        cfg = {**exp.validate({**TINY, "model": name, "baseline_prior_var": 10.0}), "bilinear_rank": 0}
        m = build_model(name, (4 * V)(G), Scalar(G), G, cfg, hamiltonian=True)
        total = sum(float((p.detach() ** 2).sum()) for p in m.parameters())
        assert float(m.prior_penalty().detach()) == pytest.approx(total / 20.0, rel=1e-5)
        flat = build_model(name, (4 * V)(G), Scalar(G), G, exp.validate({**TINY, "model": name}), hamiltonian=True)
        assert float(flat.prior_penalty()) == 0.0
    cfg = exp.validate({**TINY, "model": "rpp", "baseline_prior_var": 1e-6})
    rpp = build_model("rpp", (4 * V)(G), Scalar(G), G, cfg, hamiltonian=True)
    ref = build_model("rpp", (4 * V)(G), Scalar(G), G, exp.validate({**TINY, "model": "rpp"}), hamiltonian=True)
    rpp.load_state_dict(ref.state_dict())
    assert float(rpp.prior_penalty().detach()) == pytest.approx(float(ref.prior_penalty().detach()))
    assert "baseline_prior_var" not in exp.identity(exp.validate({**TINY, "model": "mlp"}))
    assert exp.identity(exp.validate({**TINY, "model": "mlp", "baseline_prior_var": 10.0}))["baseline_prior_var"] == 10.0
    out = exp.run(exp.validate({**TINY, "model": "mlp", "protocol": "original", "baseline_prior_var": 10.0,
                                "epochs": 2, "checkpoint_every": 0}), PrintLogger(tmp_path / "d", every=10**9))
    assert np.isfinite(out["val_mse"])
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    specs = load_specs(root / "grids/paper/windy_pendulum_decayed_baselines.yaml")
    assert len(specs) == 20 and {s.config["model"] for s in specs} == {"mlp", "emlp"}
    assert {(s.config["protocol"], s.config["baseline_prior_var"], s.config["epochs"]) for s in specs} == {
        ("original", 10.0, 1000)}


@pytest.mark.parametrize("twin, base, added", [
    ("symmetry_pendulum_objax_adam", "symmetry_pendulum",
     {"protocol": "original", "optimizer": "objax_adam", "baseline_prior_var": 10.0}),
    ("inertia_objax_adam", "inertia", {"optimizer": "objax_adam"}),
    ("windy_pendulum_objax_adam", "windy_pendulum_original", {"optimizer": "objax_adam"}),
])
def test_objax_adam_grids_are_their_base_grid_plus_only_the_named_settings(twin, base, added):
    """A grid that replicates another under the original's optimiser differs from it in exactly the
    settings its header names, job for job (same seeds, groups, models, overrides)."""
    from jobs.grid import load_specs

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    twin_specs, base_specs = load_specs(root / f"grids/paper/{twin}.yaml"), load_specs(root / f"grids/paper/{base}.yaml")
    assert len(twin_specs) == len(base_specs)
    assert sorted(repr(sorted({**s.config, **added}.items())) for s in base_specs) == sorted(
        repr(sorted(s.config.items())) for s in twin_specs)


def test_early_rpp_init_is_the_original_mixed_linear_before_24f7264(tmp_path):
    """``rpp_init: early`` (445eba9:rpp/objax.py): every RPP linear layer's free weight is a tenth of a
    0.9-scaled orthogonal matrix whose projection is its equivariant weight (its free bias likewise, from
    0.9 U(0,1)/sqrt(out)); the gated nonlinearities lose their free path; the default keeps the released
    init and the old job identities; a model with it trains."""
    from rpp import nn as rnn
    from rpp.experiments.models import build_model
    from rpp.reps import Scalar

    exp = get("windy_pendulum")
    G = O2eR3()
    cfg = exp.validate({**TINY, "model": "rpp", "rpp_init": "early"})
    torch.manual_seed(0)
    m = build_model("rpp", (4 * V)(G), Scalar(G), G, cfg, hamiltonian=True)
    linears = [x for x in m.modules() if isinstance(x, rnn.RPPLinear)]
    assert linears
    for lin in linears:
        raw = 10.0 * lin.weight_basic.detach()
        assert torch.allclose(lin.equivariant_weight(), lin.weight_basis.projector(raw), atol=1e-6)
        sv = torch.linalg.svdvals(raw)
        assert torch.allclose(sv, torch.full_like(sv, 0.9), atol=1e-5)  # 0.9 x an orthogonal matrix
        b0 = 10.0 * lin.bias_basic.detach()
        assert (b0 >= 0).all() and (b0 <= 0.9 / lin.out_features ** 0.5 + 1e-7).all() and b0.max() > 0
        assert torch.allclose(lin.equivariant_bias(), lin.bias_basis.projector(b0), atol=1e-6)
    assert not any(isinstance(x, rnn.RPPGatedNonlinearity) for x in m.modules())
    assert sum(isinstance(x, rnn.GatedNonlinearity) for x in m.modules()) == TINY["num_layers"]
    head = build_model("rpp", (4 * V)(G), Scalar(G), G, exp.validate({**TINY, "model": "rpp"}), hamiltonian=True)
    assert any(isinstance(x, rnn.RPPGatedNonlinearity) for x in head.modules())
    assert all(float(x.weight_basic.detach().norm()) < 0.01 * float(x.equivariant_weight().detach().norm())
               for x in head.modules() if isinstance(x, rnn.RPPLinear))  # the released init: 1e-3
    assert "rpp_init" not in exp.identity(exp.validate({**TINY, "model": "rpp"}))
    assert exp.identity(cfg)["rpp_init"] == "early"
    z = torch.randn(4, 12)
    assert torch.isfinite(m.dynamics(z)).all()
    out = exp.run(exp.validate({**TINY, "model": "rpp", "rpp_init": "early", "protocol": "original",
                                "epochs": 2, "checkpoint_every": 0}), PrintLogger(tmp_path / "early", every=10**9))
    assert np.isfinite(out["val_mse"])
