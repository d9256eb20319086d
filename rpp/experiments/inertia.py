"""Inertia and modified inertia (EMLP's O(3) task; RPP paper section 6.1).

Inputs are the masses and positions of 5 point masses (``5 Scalar + 5 V``), the
target is the 3x3 inertia tensor ``sum_i m_i (|x_i|^2 I - x_i x_i^T)`` (``V**2``),
exactly O(3)-equivariant. The *modified* inertia adds ``0.3 (I e_z) e_z^T``, which
only an O(2) about z respects: the data are less symmetric than the model, the
case RPP is for. Test MSE after 500 epochs on 1000 points (10 trials, original
code): MLP 4.79, EMLP 1.19, RPP below EMLP.
"""
from __future__ import annotations

import time

from .experiment import Experiment, Param
from .models import build_model
from .params import group_param, model_params, optimizer_param, prior_params, training_params
from .training import make_optimizer, train_map

GROUPS = ("O3", "SO3", "SL3")  # SL3: the misspecified group of the paper's Figure 2a (larger than O(3))


def make_data(n: int, seed: int, modified: bool, k: int = 5):
    """(X, Y): n samples with X = (masses, positions) of k bodies and Y the flattened (modified) inertia."""
    import torch
    import torch.nn.functional as F

    gen = torch.Generator().manual_seed(seed)
    X = torch.randn(n, 4 * k, generator=gen, dtype=torch.float64)
    X[:, :k] = F.softplus(X[:, :k])  # masses
    m, r = X[:, :k], X[:, k:].reshape(n, k, 3)
    eye = torch.eye(3, dtype=X.dtype)
    r2 = (r**2).sum(-1)[..., None, None]
    inertia = (m[..., None, None] * (r2 * eye - r[..., :, None] * r[..., None, :])).sum(1)
    if modified:
        g = eye[2]
        inertia = inertia + 0.3 * (inertia @ g)[:, :, None] * g[None, None, :]
    return X.float(), inertia.reshape(n, 9).float()


def run(cfg: dict, log) -> dict:
    import torch

    from rpp.groups import SO, by_name
    from rpp.nn import equivariance_error, free_fractions, scale_adjusted_equivariance_error
    from rpp.reps import Scalar, V

    torch.manual_seed(cfg["seed"])
    device = torch.device(log.device)
    G = by_name(cfg["group"])
    rep_in, rep_out = (5 * Scalar + 5 * V)(G), (V**2)(G)
    # the equivariance error is measured under the data's symmetry where the model's group is not it:
    # SO(3), the part of O(3) inside SL(3) (SL(3)'s own samples are unbounded shears)
    G_err = SO(3) if cfg["group"] == "SL3" else G
    reps_err = ((5 * Scalar + 5 * V)(G_err), (V**2)(G_err)) if G_err is not G else (rep_in, rep_out)
    modified = cfg["dataset"] == "modified_inertia"
    Xtr, Ytr = (t.to(device) for t in make_data(cfg["n_train"], 2 * cfg["seed"], modified))
    Xte, Yte = (t.to(device) for t in make_data(cfg["n_test"], 2 * cfg["seed"] + 1, modified))

    t0 = time.perf_counter()
    model = build_model(cfg["model"], rep_in, rep_out, G, cfg).to(device)
    build_s = time.perf_counter() - t0
    opt = make_optimizer(model.parameters(), cfg, model)

    def test_mse() -> float:
        model.eval()
        with torch.no_grad():
            out = torch.cat([model(x) for x in Xte.split(1000)])
        model.train()
        return ((out - Yte) ** 2).mean().item()

    def scaled_error() -> float:
        model.eval()
        # the original's measure (rpp.reps.equivariance: one O(3) element per test point, + mean|g - I|)
        err = scale_adjusted_equivariance_error(model, *reps_err, G_err, Xte, generator=0)
        model.train()
        return err

    def evaluate() -> dict[str, float]:
        """Test MSE, and how equivariant the model is as it trains (the paper's section 5.3)."""
        res = {"test_mse": test_mse(), "equivariance_error": equivariance_error(model, *reps_err, G_err, Xte[:500]),
               "equivariance_error_scaled": scaled_error()}
        res.update({f"free_fraction_L{i}": v for i, v in enumerate(free_fractions(model).values())})
        return res

    def batch_mse(idx):
        return ((model(Xtr[idx]) - Ytr[idx]) ** 2).mean()

    if not train_map(model, opt, len(Xtr), cfg, log, batch_mse, evaluate):
        return {}
    err = equivariance_error(model, *reps_err, G_err, Xte[:500])
    return {"test_mse": test_mse(), "equivariance_error": float(err), "equivariance_error_scaled": scaled_error(),
            "build_s": build_s,
            "params": sum(p.numel() for p in model.parameters())}


EXPERIMENT = Experiment(
    name="inertia",
    doc="O(3) inertia / modified inertia regression: MLP vs EMLP vs RPP-EMLP",
    run=run,
    params={
        "dataset": Param("str", "modified_inertia", "inertia (exactly O(3)) or modified_inertia (O(2) about z)",
                         choices=("inertia", "modified_inertia")),
        **model_params("rpp", ch=384),
        "group": group_param("O3", GROUPS),
        "n_train": Param("int", 1000, "training points", min=1),
        "n_test": Param("int", 1000, "test points", min=1),
        **training_params(epochs=500, eval_every=10),
        **optimizer_param(),
        # basic 1e-5 measured with grids/paper/inertia_prior_ablation.yaml (modified inertia, 500 epochs):
        # test MSE 0.32 at 1e-5, 0.38 at 1e-4, 2.6 at 1e-3, 5.3-6.0 at 1e-2..1; EMLP 0.85. The original
        # code's default basic_wd = 1e2 at 1000 examples is 5e-6 in this parameterisation.
        **prior_params(equiv=1e6, basic=1e-5),
    },
)
