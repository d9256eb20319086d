"""UCI regression with convolutional, fully connected and RPP (conv + fully connected) networks (RPP
paper 5.4, C.2; original code experiments/UCI/, docs/original-code/transition-cifar-uci.md section C).

A data set's features are zero-padded at the end to ``h * w`` and laid out row-major on an ``h x w``
grid (the original's grid per data set, else the smallest square), so a convolution's translation
prior is deliberately wrong: RPP should fall back on its fully connected path. One job = one (data
set, model, seed).

Models (``num_layers`` blocks of 32 channels, ``relu(conv(x) + linear(flatten x))`` for ``rpp``, one
path only for ``conv`` / ``mlp``, no batch norm or pooling, then a linear head; the code's 4 blocks,
where the appendix says 3): rpp's paths carry the original's weight decays (conv 1e-4, basic 1e-2,
converted with ``prior_var_from_wd`` at the training-set size), the baselines are unregularised, as
there (``baseline_decay: true`` gives the conv model ``conv_wd`` and the MLP ``basic_wd``, to tune them
as RPP's decays are tuned). Adam, cosine schedule per epoch (the original stepped its cosine per batch, which made the rate
periodic on data sets of several batches), MSE loss.

Data (no downloads): ``<data_dir>/<name>/<name>.mat`` with a ``data`` array (the common UCI regression
bundle the original read; target = last column), or ``<data_dir>/<name>.csv`` (the same layout, no
header), ``data_dir`` from the config or ``$RPP_DATA``; ``diabetes`` is scikit-learn's bundled set
(442 x 10), so the pipeline runs offline. ``split``: ``original`` (first 80% train, last 20% test, in
file order: every seed sees the same split) or ``shuffled`` (a seeded permutation). ``standardize``:
``none`` (the original) or ``zscore`` (features and target by the training set's mean and std; errors
reported in the target's units either way). Each job's summary records ``data_digest`` (:func:`digest`
of the rows it read). Metrics: test RMSE, and the Gaussian NLL of the test
targets under a homoscedastic noise whose variance is fitted on held-out residuals: ``val_fraction`` of
the training rows (the last ones, after any shuffle, or with ``val_rows: random`` a seeded random
choice of them) are kept out of training for it, and ``val_rmse`` is measured on them. With
``val_fraction: 0`` (the default, as the runs before it) the variance is fitted on the training
residuals, which makes the NLL explode for a model that interpolates its training set.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .experiment import Experiment, Param
from .params import optimizer_param, training_params

# the original's grids (uci_helpers.uci_reps; airfoil as its later, overriding entry)
GRIDS = {"yacht": (3, 2), "bike": (5, 4), "breastcancer": (6, 6), "buzz": (9, 9), "concrete": (3, 3),
         "elevators": (5, 4), "energy": (3, 3), "fertility": (3, 3), "forest": (4, 3), "gas": (12, 11),
         "housing": (4, 4), "keggdirected": (5, 4), "keggundirected": (7, 4), "pendulum": (3, 3),
         "protein": (3, 3), "skillcraft": (5, 4), "wine": (4, 3), "airfoil": (6, 6)}
BUNDLED = ("diabetes",)


class MissingData(FileNotFoundError):
    """A data set's files are not where the loader looks (the message names the paths)."""


def data_dir(cfg_dir: str | None) -> Path:
    return Path(cfg_dir or os.environ.get("RPP_DATA") or "data")


def data_paths(name: str, root: Path) -> list[Path]:
    """Where ``name`` is looked for, in order."""
    return [root / name / f"{name}.mat", root / f"{name}.csv"]


def load(name: str, root: Path) -> np.ndarray:
    """``(N, d + 1)`` float64 rows (features, then the target), in file order."""
    if name == "diabetes":
        from sklearn.datasets import load_diabetes

        X, y = load_diabetes(return_X_y=True, scaled=False)
        return np.concatenate([X, y[:, None]], 1).astype(np.float64)
    mat, csv = data_paths(name, root)
    if mat.is_file():
        from scipy.io import loadmat

        return np.asarray(loadmat(mat)["data"], dtype=np.float64)
    if csv.is_file():
        return np.loadtxt(csv, delimiter=",", dtype=np.float64, ndmin=2)
    raise MissingData(f"UCI data set {name!r} not found: expected {mat} (a 'data' array, target last) or {csv}; "
                      "set data_dir or $RPP_DATA (the UCI regression .mat bundle of Wilson et al.; see the README)")


def digest(rows: np.ndarray) -> str:
    """SHA-256 (first 16 hex digits) of the rows as loaded, float64 row-major: the same for a .mat and a
    .csv holding the same numbers, so two machines can tell whether they ran on the same data."""
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(rows, dtype=np.float64).tobytes()).hexdigest()[:16]


def grid_shape(name: str, d: int) -> tuple[int, int]:
    if name in GRIDS and GRIDS[name][0] * GRIDS[name][1] >= d:
        return GRIDS[name]
    side = math.isqrt(d - 1) + 1 if d > 1 else 1
    return side, side


def as_images(X: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Features zero-padded at the end and reshaped row-major: ``(N, 1, h, w)``."""
    h, w = shape
    out = np.zeros((len(X), h * w), dtype=X.dtype)
    out[:, :X.shape[1]] = X
    return out.reshape(len(X), 1, h, w)


def build_net(model: str, shape: tuple[int, int], cfg: dict, n_train: int, device):
    import torch
    from torch import nn

    from rpp.nn import RPPConv, prior_var_from_wd

    def var(wd):
        return prior_var_from_wd(wd, n_train) if wd > 0 else None

    decayed = model == "rpp" or cfg.get("baseline_decay", False)
    blocks: list[nn.Module] = []
    cin = 1
    for _ in range(cfg["num_layers"]):
        blocks += [RPPConv(cin, cfg["ch"], 3, shape, conv=model != "mlp", linear=model != "conv",
                           equiv_prior_var=var(cfg["conv_wd"]) if decayed and model != "mlp" else None,
                           basic_prior_var=var(cfg["basic_wd"]) if decayed and model != "conv" else None), nn.ReLU()]
        cin = cfg["ch"]
    net = nn.Sequential(*blocks, nn.Flatten(), nn.Linear(cfg["ch"] * shape[0] * shape[1], 1)).to(device)

    from rpp.nn.priors import prior_penalty

    net.prior_penalty = lambda include_bias=True: prior_penalty(net, include_bias=include_bias)
    return net.to(torch.get_default_dtype())


def run(cfg: dict, log) -> dict:
    import torch

    from rpp.nn import free_fractions

    from .training import make_optimizer, train_map

    torch.manual_seed(cfg["seed"])
    device = torch.device(log.device)
    rows = load(cfg["dataset"], data_dir(cfg["data_dir"]))
    data_digest = digest(rows)
    if cfg["split"] == "shuffled":
        rows = rows[np.random.default_rng(1000 + cfg["seed"]).permutation(len(rows))]
    n_fit = int(len(rows) * (1 - cfg["test_fraction"]))  # training + validation rows
    if not cfg["val_fraction"] < 0.9:
        raise ValueError(f"val_fraction must be below 0.9, got {cfg['val_fraction']}")
    n_val = int(round(n_fit * cfg["val_fraction"]))
    n_tr = n_fit - n_val
    if cfg["val_rows"] == "random" and n_val:  # a seeded choice of held-out rows among the training rows
        fit = np.random.default_rng(2000 + cfg["seed"]).permutation(n_fit)
        rows = np.concatenate([rows[fit], rows[n_fit:]])
    X, y = rows[:, :-1], rows[:, -1]
    mx, sx, my, sy = np.zeros(X.shape[1]), np.ones(X.shape[1]), 0.0, 1.0
    if cfg["standardize"] == "zscore":
        mx, sx = X[:n_tr].mean(0), X[:n_tr].std(0)
        sx[sx == 0] = 1.0
        my, sy = float(y[:n_tr].mean()), float(y[:n_tr].std() or 1.0)
    shape = grid_shape(cfg["dataset"], X.shape[1])
    imgs = as_images((X - mx) / sx, shape)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32, device=device)  # noqa: E731
    Xtr, ytr = t(imgs[:n_tr]), t((y[:n_tr] - my) / sy)
    Xva, yva = t(imgs[n_tr:n_fit]), t((y[n_tr:n_fit] - my) / sy)
    Xte, yte = t(imgs[n_fit:]), t((y[n_fit:] - my) / sy)

    net = build_net(cfg["model"], shape, cfg, n_tr, device)
    opt = make_optimizer(net.parameters(), cfg, net)
    epochs = cfg["epochs"]

    def predict(x):
        return torch.cat([net(b).squeeze(-1) for b in x.split(1000)])

    def metrics() -> dict[str, float]:
        with torch.no_grad():
            r_tr = (predict(Xtr) - ytr) * sy
            r_te = (predict(Xte) - yte) * sy
            r_va = (predict(Xva) - yva) * sy if n_val else r_tr
        noise = float(r_va.pow(2).mean()) + 1e-12  # homoscedastic noise, fitted on held-out rows if any
        nll = 0.5 * math.log(2 * math.pi * noise) + float(r_te.pow(2).mean()) / (2 * noise)
        out = {"test_rmse": float(r_te.pow(2).mean().sqrt()), "test_nll": nll,
               "train_rmse": float(r_tr.pow(2).mean().sqrt())}
        if n_val:
            out["val_rmse"] = float(r_va.pow(2).mean().sqrt())
        return out

    def evaluate() -> dict[str, float]:
        res = metrics()
        res.update({f"free_fraction_L{i}": v for i, v in enumerate(free_fractions(net).values())})
        return res

    cosine = (lambda e: 0.5 * (1 + math.cos(math.pi * e / epochs))) if cfg["schedule"] == "cosine" else None
    if not train_map(net, opt, n_tr, cfg, log, lambda idx: (net(Xtr[idx]).squeeze(-1) - ytr[idx]).pow(2).mean(),
                     evaluate, lr_factor=cosine):
        return {}
    return {**metrics(), "n_train": n_tr, "n_val": n_val, "n_test": len(rows) - n_fit, "data_digest": data_digest, "features": int(X.shape[1]),
            "grid": f"{shape[0]}x{shape[1]}", "params": sum(p.numel() for p in net.parameters())}


def check(cfg: dict) -> None:
    """At submit: the data set must be readable here (one line naming the paths otherwise)."""
    if cfg["dataset"] in BUNDLED:
        return
    root = data_dir(cfg["data_dir"])
    if not any(p.is_file() for p in data_paths(cfg["dataset"], root)):
        raise MissingData(f"UCI data set {cfg['dataset']!r} not found: expected "
                          f"{' or '.join(str(p) for p in data_paths(cfg['dataset'], root))}")


EXPERIMENT = Experiment(
    name="uci",
    doc="UCI regression on a feature grid: conv vs fully connected vs RPP (conv + fully connected)",
    run=run,
    check=check,
    check_key="dataset",
    params={
        "dataset": Param("str", "diabetes", "a UCI set (see GRIDS) or diabetes (bundled with scikit-learn)"),
        "data_dir": Param("str", None, "where the data sets are (default: $RPP_DATA, else ./data)"),
        "model": Param("str", "rpp", "conv, mlp (fully connected) or rpp (both paths)", choices=("conv", "mlp", "rpp")),
        "split": Param("str", "original", "original (first 80% train, file order) or shuffled (by seed)",
                       choices=("original", "shuffled")),
        "test_fraction": Param("float", 0.2, "the held-out share of the rows", min=0.01),
        "val_fraction": Param("float", 0.0, "share of the training rows held out to fit the NLL's noise "
                              "variance (0: fitted on the training residuals; below 0.9)", min=0.0, since="0.3"),
        "val_rows": Param("str", "last", "which training rows val_fraction holds out: the last ones, or a "
                          "random choice per seed", choices=("last", "random"), since="0.4"),
        "standardize": Param("str", "none", "none (the original) or zscore (by the training set)",
                             choices=("none", "zscore")),
        "schedule": Param("str", "cosine", "cosine (per epoch) or constant learning rate", choices=("cosine", "constant")),
        "ch": Param("int", 32, "channels of each block", min=1),
        "num_layers": Param("int", 4, "blocks (the original code's 4; the appendix says 3)", min=1),
        "conv_wd": Param("float", 1e-4, "rpp: the original's weight decay on the conv path (0: flat)", min=0),
        "basic_wd": Param("float", 1e-2, "rpp: the original's weight decay on the fully connected path", min=0),
        "baseline_decay": Param("bool", False, "conv / mlp too: conv_wd on the conv path, basic_wd on the fully "
                                "connected one (the original's baselines had none)", since="0.4"),
        **training_params(epochs=3000, eval_every=100, checkpoint_every=500, batch_size=500, lr=1e-3),
        **optimizer_param(),
    },
)
