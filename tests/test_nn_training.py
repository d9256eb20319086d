"""A short real training run: on the (symmetric) inertia task with little data, EMLP and RPP-EMLP
generalise better than the same-width MLP."""
from __future__ import annotations

import torch

from rpp.groups import O
from rpp.nn import EMLP, MLP, RPPEMLP, equivariance_error, wd_from_prior_var, prior_var_from_wd
from rpp.reps import Scalar, V



def inertia_data(n: int, gen: torch.Generator, k: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    """emlp's Inertia task: masses m_i = softplus(N(0,1)), positions x_i ~ N(0, I_3) (layout
    k*Scalar + k*V); target sum_i m_i (|x_i|^2 I - x_i x_i^T) flattened (V**2)."""
    X = torch.randn(n, 4 * k, generator=gen, dtype=torch.float64)
    X[:, :k] = torch.nn.functional.softplus(X[:, :k])
    m, r = X[:, :k], X[:, k:].reshape(n, k, 3)
    eye = torch.eye(3, dtype=X.dtype)
    r2 = (r ** 2).sum(-1)[..., None, None]
    Y = (m[:, :, None, None] * (r2 * eye - r[..., :, None] * r[..., None, :])).sum(1).reshape(n, 9)
    return X.float(), Y.float()


def test_emlp_and_rpp_beat_mlp_on_inertia_with_little_data():
    G, rin, rout = O(3), 5 * Scalar + 5 * V, V ** 2
    n_train, steps, ch = 200, 600, 128
    gen = torch.Generator().manual_seed(0)
    Xtr, Ytr = inertia_data(n_train, gen)
    Xte, Yte = inertia_data(1000, gen)
    scale = Ytr.std()  # a scalar rescaling keeps the target equivariant
    Ytr, Yte = Ytr / scale, Yte / scale
    # RPP with the inertia experiments' tight free-path prior: the original basic_wd = 1e2 at 1000
    # examples, i.e. s_basic^2 = 5e-6; expressed for this data set size
    basic_var = prior_var_from_wd(1e2, 1000) * 1000 / n_train
    assert abs(wd_from_prior_var(basic_var, n_train) - 1e2) < 1e-6
    builders = {
        "mlp": lambda: MLP(rin, rout, G, ch=ch, num_layers=2),
        "emlp": lambda: EMLP(rin, rout, G, ch=ch, num_layers=2),
        "rpp": lambda: RPPEMLP(rin, rout, G, ch=ch, num_layers=2, basic_prior_var=basic_var),
    }
    test_mse, models = {}, {}
    for name, build in builders.items():
        torch.manual_seed(0)
        model = build()
        opt = torch.optim.Adam(model.parameters(), lr=3e-3)
        for _ in range(steps):
            opt.zero_grad()
            loss = (model(Xtr) - Ytr).pow(2).mean()
            if name == "rpp":
                loss = loss + model.prior_penalty() / n_train
            loss.backward()
            opt.step()
        with torch.no_grad():
            test_mse[name] = float((model(Xte) - Yte).pow(2).mean())
        models[name] = model
    # measured (seed 0): mlp 0.30, emlp 0.15, rpp 0.14 -- the MLP fits the training set (~1e-5) but
    # not the symmetry
    assert test_mse["emlp"] < 0.8 * test_mse["mlp"], test_mse
    assert test_mse["rpp"] < 0.8 * test_mse["mlp"], test_mse
    assert test_mse["emlp"] < 0.5, test_mse  # learned something: the target's variance is ~1
    with torch.no_grad():
        x = Xte[:256].double()
        errs = {k: equivariance_error(m.double(), rin, rout, G, x) for k, m in models.items()}
    assert errs["emlp"] < 1e-9 and errs["rpp"] < 0.1 * errs["mlp"], errs
