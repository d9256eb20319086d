"""Windy pendulum: how much the original code's solver settings change the training gradient, and what they cost.

The original trained through jax's ``odeint``: dopri5 at rtol 1e-4, atol 1.4e-8, differentiated by the
adjoint ODE solved backwards. Ours backpropagates through torchdiffeq's dopri5 steps at rtol = atol =
1e-4. For an MLP and an EMLP energy (ch 128, 3 layers, after 30 training steps so the field is not
trivial), one full-batch (500 chunks) loss gradient with each setting: seconds, and the relative
difference of the gradient from ours. A gradient that differs by 0.1% cannot explain a 5x gap in test
error; this measures it rather than assuming it.

Examples:
  python bench/windy_gradients.py
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ holds queue.py, which would shadow the standard library's queue (torch imports it)
sys.path = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import torch  # noqa: E402
from torchdiffeq import odeint, odeint_adjoint  # noqa: E402

from rpp.experiments.models import build_model  # noqa: E402
from rpp.experiments.windy_pendulum import make_chunks  # noqa: E402
from rpp.groups import O2eR3  # noqa: E402
from rpp.reps import Scalar, V  # noqa: E402


class Field(torch.nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, _t, z):
        return self.model.dynamics(z)


def loss(model, data, ts, atol: float, adjoint: bool) -> torch.Tensor:
    solve = odeint_adjoint if adjoint else odeint
    kw = {"adjoint_params": tuple(model.parameters())} if adjoint else {}
    pred = solve(Field(model), data[:, 0], ts, method="dopri5", rtol=1e-4, atol=atol, **kw).transpose(0, 1)
    return ((pred - data) ** 2).mean()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default: 1, as a worker slot)")
    ap.add_argument("--models", nargs="+", choices=("mlp", "emlp"), default=["mlp", "emlp"])
    args = ap.parse_args()
    if args.threads < 1:
        ap.error(f"--threads must be at least 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    G = O2eR3()
    data = torch.as_tensor(make_chunks(500, 0, 0.01), dtype=torch.float32)
    ts = torch.arange(5, dtype=torch.float32) * 0.2
    settings = [("ours: backprop, atol 1e-4", 1e-4, False), ("backprop, atol 1.4e-8", 1.4e-8, False),
                ("adjoint, atol 1e-4", 1e-4, True), ("original: adjoint, atol 1.4e-8", 1.4e-8, True)]
    for name in args.models:
        torch.manual_seed(0)
        cfg = {"ch": 128, "num_layers": 3, "bilinear_rank": 0, "equiv_prior_var": 100.0, "basic_prior_var": 10.0}
        model = build_model(name, (4 * V)(G), Scalar(G), G, cfg, hamiltonian=True)
        opt = torch.optim.Adam(model.parameters(), lr=3e-3)
        for _ in range(30):
            opt.zero_grad()
            loss(model, data, ts, 1e-4, False).backward()
            opt.step()
        params = list(model.parameters())
        ref = base_s = None
        for label, atol, adjoint in settings:
            t = time.perf_counter()
            grads = torch.autograd.grad(loss(model, data, ts, atol, adjoint), params, allow_unused=True)
            dt = time.perf_counter() - t
            flat = torch.cat([(g if g is not None else torch.zeros_like(p)).reshape(-1) for g, p in zip(grads, params)])
            if ref is None:
                ref, base_s = flat, dt
            diff = float((flat - ref).norm() / ref.norm())
            print(f"{name:5s} {label:32s} {dt:6.2f} s ({dt / base_s:4.1f}x ours)  gradient vs ours: {diff:.2g}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
