"""Image classification with convolutional, fully connected and RPP (conv + fully connected) networks
(RPP paper 5.4, C.2; original code experiments/cifar/, docs/original-code/transition-cifar-uci.md).

Registered as ``cifar10``; ``dataset`` is ``cifar10`` (its python batches under ``<data_dir>/
cifar-10-batches-py/``, each file checked against the published MD5 before it is read, and read
without running code from it) or ``digits`` (scikit-learn's bundled 8 x 8 digits, 1797 images,
zero-padded to 16 x 16, so the pipeline runs offline; a seeded 80/20 split). The network is
:class:`rpp.nn.RPPConvNet` (the original's ``RPP_D_Conv``: 8 strided blocks, width ``alpha``) in mode
``rpp`` (both paths), ``conv`` or ``mlp`` (fully connected only); each path carries its weight decay
(the original's best: conv 1e-4, basic 1e-3, converted with ``prior_var_from_wd`` at the training-set
size) in every mode. The original trained with SGD 0.1 (momentum 0.9), cosine, 400 epochs, batch 128,
flips and crops; the appendix says Adam 0.05 for 200 epochs: ``optimizer`` chooses, ``augment`` turns
on the flips and 4-pixel crops (CIFAR only). Metrics: test accuracy and NLL, the free fraction per block.
"""
from __future__ import annotations

import hashlib
import math
import os
import pickle
from pathlib import Path

import numpy as np

from .experiment import Experiment, Param
from .params import training_params

CIFAR_DIR = "cifar-10-batches-py"
CIFAR_MD5 = {  # as published with the archive (and listed by torchvision)
    "data_batch_1": "c99cafc152244af753f735de768cd75f", "data_batch_2": "d4bba439e000b95fd0a9bffe97cbabec",
    "data_batch_3": "54ebc095f3ab1f0389bbae665268c751", "data_batch_4": "634d18415352ddfa80567beed471001a",
    "data_batch_5": "482c414d41f54cd18b22e5b47cb7c3cb", "test_batch": "40351d587109b95175f43aff81a1287e",
}


class BadData(OSError):
    """A data set's files are missing or are not the published ones (the message says which)."""


def data_dir(cfg_dir: str | None) -> Path:
    return Path(cfg_dir or os.environ.get("RPP_DATA") or "data")


def md5(path: Path) -> str:
    h = hashlib.md5()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class _BatchUnpickler(pickle.Unpickler):
    """A CIFAR batch is a dict of bytes, lists and numpy arrays: nothing else is loaded."""

    ALLOWED = {("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
               ("numpy", "ndarray"), ("numpy", "dtype")}

    def find_class(self, module, name):
        if (module, name) == ("_codecs", "encode"):  # how protocol 2 writes bytes from Python 3
            import codecs

            return codecs.encode
        if (module, name) in self.ALLOWED:
            import numpy

            return getattr(numpy, name) if module == "numpy" else getattr(
                getattr(numpy, "_core", None) or numpy.core, "multiarray")._reconstruct
        raise pickle.UnpicklingError(f"a CIFAR batch refers to {module}.{name}: not loaded")


def load_cifar(root: Path, md5s: dict[str, str] = CIFAR_MD5) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x_train (50000, 3, 32, 32) uint8, y_train, x_test, y_test)`` from the python batches."""
    folder = root / CIFAR_DIR
    xs, ys = {}, {}
    for name, want in md5s.items():
        path = folder / name
        if not path.is_file():
            raise BadData(f"CIFAR-10 file {path} not found: put the python version's {CIFAR_DIR}/ "
                          "(cifar-10-python.tar.gz, MD5 c58f30108f718f92721af3b95e74349a) under data_dir or $RPP_DATA")
        got = md5(path)
        if got != want:
            raise BadData(f"CIFAR-10 file {path} has MD5 {got}, not the published {want}")
        with open(path, "rb") as f:
            batch = _BatchUnpickler(f, encoding="bytes").load()
        xs[name] = np.asarray(batch[b"data"], dtype=np.uint8).reshape(-1, 3, 32, 32)
        ys[name] = np.asarray(batch[b"labels"], dtype=np.int64)
    train = [n for n in md5s if n != "test_batch"]
    return (np.concatenate([xs[n] for n in train]), np.concatenate([ys[n] for n in train]),
            xs["test_batch"], ys["test_batch"])


def load_digits(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """scikit-learn's 8 x 8 digits (values 0-16), zero-padded to 16 x 16, split 80/20 by ``seed``."""
    from sklearn.datasets import load_digits as sk_digits

    X, y = sk_digits(return_X_y=True)
    imgs = np.zeros((len(X), 1, 16, 16), dtype=np.float32)
    imgs[:, 0, 4:12, 4:12] = X.reshape(-1, 8, 8) / 16.0
    order = np.random.default_rng(1000 + seed).permutation(len(X))
    n_tr = int(0.8 * len(X))
    tr, te = order[:n_tr], order[n_tr:]
    return imgs[tr], y[tr].astype(np.int64), imgs[te], y[te].astype(np.int64)


def run(cfg: dict, log) -> dict:
    import torch
    import torch.nn.functional as F

    from rpp.nn import RPPConvNet, free_fractions, prior_var_from_wd

    from .training import train_map

    torch.manual_seed(cfg["seed"])
    device = torch.device(log.device)
    if cfg["dataset"] == "cifar10":
        xtr, ytr, xte, yte = load_cifar(data_dir(cfg["data_dir"]))
        mean = xtr.reshape(len(xtr), 3, -1).mean((0, 2)) / 255.0
        std = xtr.reshape(len(xtr), 3, -1).std((0, 2)) / 255.0
        norm = lambda x: (x / 255.0 - mean[None, :, None, None]) / std[None, :, None, None]  # noqa: E731
        xtr, xte = norm(xtr).astype(np.float32), norm(xte).astype(np.float32)
    else:
        xtr, ytr, xte, yte = load_digits(cfg["seed"])
    n_tr = len(xtr)
    Xtr, Xte = torch.as_tensor(xtr, device=device), torch.as_tensor(xte, device=device)
    Ytr, Yte = torch.as_tensor(ytr, device=device), torch.as_tensor(yte, device=device)

    def var(wd):
        return prior_var_from_wd(wd, n_tr) if wd > 0 else None

    mode = {"rpp": "rpp", "conv": "conv", "mlp": "fc"}[cfg["model"]]
    net = RPPConvNet(Xtr.shape[1], 10, Xtr.shape[-1], alpha=cfg["alpha"], mode=mode,
                     equiv_prior_var=var(cfg["conv_wd"]), basic_prior_var=var(cfg["basic_wd"])).to(device)
    if cfg["optimizer"] == "sgd":
        opt = torch.optim.SGD(net.parameters(), lr=cfg["lr"], momentum=0.9)
    else:
        opt = torch.optim.Adam(net.parameters(), lr=cfg["lr"])
    epochs = cfg["epochs"]

    def augment(x):
        if not cfg["augment"] or cfg["dataset"] != "cifar10":
            return x
        # the global stream: train_map checkpoints it, so a resumed run draws the same augmentations
        flip = torch.rand(len(x)) < 0.5
        x = torch.where(flip.to(x.device)[:, None, None, None], x.flip(-1), x)
        pad = F.pad(x, (4, 4, 4, 4))
        i, j = torch.randint(0, 9, (2,)).tolist()
        return pad[..., i:i + x.shape[-2], j:j + x.shape[-1]]

    def batch_loss(idx):
        return F.cross_entropy(net(augment(Xtr[idx])), Ytr[idx])

    def metrics() -> dict[str, float]:
        net.eval()
        with torch.no_grad():
            logits = torch.cat([net(b) for b in Xte.split(1000)])
        net.train()
        return {"test_accuracy": float((logits.argmax(-1) == Yte).float().mean()),
                "test_nll": float(F.cross_entropy(logits, Yte))}

    def evaluate() -> dict[str, float]:
        res = metrics()
        res.update({f"free_fraction_L{i}": v for i, v in enumerate(free_fractions(net).values())})
        return res

    cosine = (lambda e: 0.5 * (1 + math.cos(math.pi * e / epochs))) if cfg["schedule"] == "cosine" else None
    if not train_map(net, opt, n_tr, cfg, log, batch_loss, evaluate, train_key="train_nll", lr_factor=cosine):
        return {}
    return {**metrics(), "n_train": n_tr, "n_test": len(Xte), "params": sum(p.numel() for p in net.parameters())}


def check(cfg: dict) -> None:
    """At submit: CIFAR-10's files must be here (their MD5s are checked when a job reads them)."""
    if cfg["dataset"] != "cifar10":
        return
    folder = data_dir(cfg["data_dir"]) / CIFAR_DIR
    missing = [n for n in CIFAR_MD5 if not (folder / n).is_file()]
    if missing:
        raise BadData(f"CIFAR-10 not found: {folder / missing[0]} is missing (the python version's batches, "
                      "cifar-10-python.tar.gz unpacked under data_dir or $RPP_DATA)")


EXPERIMENT = Experiment(
    name="cifar10",
    doc="image classification: conv vs fully connected vs RPP conv nets (CIFAR-10, or the bundled digits)",
    run=run,
    check=check,
    check_key="dataset",
    params={
        "dataset": Param("str", "cifar10", "cifar10 (python batches under data_dir) or digits (bundled)",
                         choices=("cifar10", "digits")),
        "data_dir": Param("str", None, "where cifar-10-batches-py/ is (default: $RPP_DATA, else ./data)"),
        "model": Param("str", "rpp", "conv, mlp (fully connected) or rpp (both paths)", choices=("conv", "mlp", "rpp")),
        "alpha": Param("int", 2, "width multiplier of RPPConvNet (the original's best: 2)", min=1),
        "optimizer": Param("str", "sgd", "sgd (the code: momentum 0.9) or adam (the appendix)", choices=("sgd", "adam")),
        "schedule": Param("str", "cosine", "cosine per epoch, or constant", choices=("cosine", "constant")),
        "augment": Param("bool", True, "CIFAR: random flips and 4-pixel crops (the code)"),
        "conv_wd": Param("float", 1e-4, "weight decay of the conv path (0: flat)", min=0),
        "basic_wd": Param("float", 1e-3, "weight decay of the fully connected path (0: flat)", min=0),
        **training_params(epochs=400, eval_every=10, checkpoint_every=10, batch_size=128, lr=0.1),
    },
)
