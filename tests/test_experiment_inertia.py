"""The inertia experiment: its data have the symmetry they claim, and a resumed run equals an uninterrupted one."""
from __future__ import annotations

import pytest
import torch

from rpp.experiments import PrintLogger, get
from rpp.experiments.inertia import make_data
from rpp.groups import O, O2eR3
from rpp.reps import Scalar, V

TINY = {"model": "rpp", "epochs": 4, "ch": 16, "n_train": 64, "n_test": 64, "batch_size": 32,
        "eval_every": 2, "checkpoint_every": 1}


def _transformed(X, Y, G, n=4):
    rep_in, rep_out = (5 * Scalar + 5 * V)(G), (V**2)(G)
    for g in G.samples(n).float():
        yield X @ rep_in.rho(g).float().T, Y @ rep_out.rho(g).float().T


def test_inertia_data_are_o3_equivariant_and_modified_only_o2():
    X, Y = make_data(50, seed=0, modified=False)
    for gX, gY in _transformed(X, Y, O(3)):
        assert torch.allclose(make_data_from(gX, modified=False), gY, atol=1e-4)
    X, Y = make_data(50, seed=0, modified=True)
    for gX, gY in _transformed(X, Y, O2eR3()):
        assert torch.allclose(make_data_from(gX, modified=True), gY, atol=1e-4)
    errs = [(make_data_from(gX, modified=True) - gY).abs().max() for gX, gY in _transformed(X, Y, O(3))]
    assert max(errs) > 1e-2  # the modification really breaks O(3)


def make_data_from(X, modified):
    """The target of make_data, recomputed for given inputs."""
    k = 5
    m, r = X[:, :k], X[:, k:].reshape(len(X), k, 3)
    eye = torch.eye(3)
    r2 = (r**2).sum(-1)[..., None, None]
    inertia = (m[..., None, None] * (r2 * eye - r[..., :, None] * r[..., None, :])).sum(1)
    if modified:
        inertia = inertia + 0.3 * inertia[:, :, 2:3] * eye[2][None, None, :]
    return inertia.reshape(len(X), 9)


def test_data_depend_on_seed_only():
    assert torch.equal(make_data(10, 3, True)[0], make_data(10, 3, True)[0])
    assert not torch.equal(make_data(10, 3, True)[0], make_data(10, 4, True)[0])


class _StopAfter(PrintLogger):
    """Asks the run to stop once it has logged ``n`` train steps."""

    def __init__(self, n, path):
        super().__init__(path, every=10**9)
        self.n = n

    def should_stop(self):
        return sum("train_mse" in s for _, s in self.history) >= self.n


def test_resumed_run_equals_uninterrupted(tmp_path):
    exp = get("inertia")
    cfg = exp.validate({**TINY, "seed": 1})
    full = exp.run(dict(cfg), PrintLogger(tmp_path / "full", every=10**9))
    first = _StopAfter(3, tmp_path / "resumed")       # stops in epoch 2, after checkpointing epoch 1
    assert exp.run(dict(cfg), first) == {}
    assert first.load_checkpoint()["epoch"] >= 1
    second = PrintLogger(tmp_path / "resumed", every=10**9)
    resumed = exp.run(dict(cfg), second)
    assert resumed["test_mse"] == full["test_mse"]
    assert resumed["equivariance_error"] == full["equivariance_error"]
    assert min(s for s, _ in second.history) >= 2      # it did not start over


def test_models_learn_and_report_equivariance(tmp_path):
    exp = get("inertia")
    out = {}
    for model in ("mlp", "emlp", "rpp"):
        cfg = exp.validate({**TINY, "model": model, "epochs": 2, "checkpoint_every": 0, "dataset": "inertia"})
        out[model] = exp.run(cfg, PrintLogger(tmp_path / model, every=10**9))
        assert torch.isfinite(torch.tensor(out[model]["test_mse"]))
    assert out["emlp"]["equivariance_error"] < 1e-4 < out["mlp"]["equivariance_error"]
    assert out["rpp"]["equivariance_error"] > out["emlp"]["equivariance_error"]
    assert out["emlp"]["equivariance_error_scaled"] < 1e-4 < out["mlp"]["equivariance_error_scaled"]
    assert out["rpp"]["equivariance_error_scaled"] > out["emlp"]["equivariance_error_scaled"]


def test_scale_adjusted_error_is_the_originals_formula():
    """One g per input and ``mean|g - I|`` in the denominator: 0 for an equivariant map, and for the
    constant map f(x) = c exactly rms(c - g c) / (rms(c) + rms(g c) + mean|g - I|) in one batch."""
    from rpp.nn import scale_adjusted_equivariance_error
    from rpp.groups import O
    from rpp.reps import V

    G = O(3)
    rep = V(G)
    x = torch.randn(7, 3, dtype=torch.float64)
    gen = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    assert scale_adjusted_equivariance_error(lambda z: 2 * z, rep, rep, G, x, gen()) < 1e-12
    c = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    err = scale_adjusted_equivariance_error(lambda z: c.expand(len(z), 3), rep, rep, G, x, gen())
    gs = G.samples(7, generator=gen())
    gc = gs @ c
    rms = lambda t: float(t.pow(2).mean().sqrt())  # noqa: E731
    want = rms(c - gc) / (rms(c.expand(7, 3)) + rms(gc) + float((gs - torch.eye(3, dtype=gs.dtype)).abs().mean()))
    assert err == pytest.approx(want, rel=1e-12) and err > 0.05


def test_equivariance_is_logged_as_it_trains(tmp_path):
    """Every evaluation logs the equivariance error and each RPP layer's free-path fraction (section 5.3's
    curves); the free fractions start near RPP's 1e-3 init and stay in [0, 1]."""
    from rpp.experiments import Logger

    seen: list[dict] = []

    class Capture(Logger):
        def _record(self, step, scalars):
            seen.append(dict(scalars))

    exp = get("inertia")
    cfg = exp.validate({"model": "rpp", "ch": 32, "num_layers": 2, "epochs": 4, "eval_every": 2, "n_train": 64,
                        "n_test": 64, "batch_size": 32, "checkpoint_every": 0})
    exp.run(cfg, Capture(tmp_path))
    evals = [s for s in seen if "test_mse" in s]
    assert len(evals) == 2
    for s in evals:
        assert 0 <= s["equivariance_error"] < 1 and 0 <= s["equivariance_error_scaled"] < 1
        fr = [s[f"free_fraction_L{i}"] for i in range(3)]  # two blocks and the head
        assert all(0 <= f < 0.1 for f in fr), fr
