"""Windy pendulum: how much objax's Adam (eps inside the square root) slows each model's parameters.

objax's Adam steps a parameter by ``lr_t * m / sqrt(v + eps)``; torch's by ``lr_t * m / (sqrt(v) + eps
sqrt(1 - b2^t))`` (the same ``lr_t``, ``m``, ``v``; rpp.optim). With eps 1e-8 their ratio per entry,

    r = (sqrt(v) + eps sqrt(1 - b2^t)) / sqrt(v + eps),

is ~1 where the RMS gradient is well above 1e-4 and ~sqrt(v) / 1e-4 below it. This trains each model of
the windy pendulum under the original protocol (``windy_pendulum_objax_adam``'s config, seed 0) with
objax's Adam and prints, at a few steps, the share of parameter entries that objax moves less than half
as far as torch's Adam would from the same state, the median ratio, and the median RMS gradient: the
models whose gradients are small per parameter are the ones objax's Adam slows. Not a pass/fail test.

Examples:
  python bench/objax_adam.py
  python bench/objax_adam.py --models mlp emlp --steps 10 100 300
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ holds queue.py, which would shadow the standard library's queue (torch imports it)
sys.path = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402

from rpp.experiments import get  # noqa: E402
from rpp.experiments.models import build_model  # noqa: E402
from rpp.experiments.windy_pendulum import flow, original_model_cfg, original_split  # noqa: E402
from rpp.groups import O2eR3  # noqa: E402
from rpp.optim import ObjaxAdam  # noqa: E402
from rpp.reps import Scalar, V  # noqa: E402


def damping_and_rms(opt: ObjaxAdam) -> tuple[np.ndarray, np.ndarray]:
    """Per parameter entry: objax's step over torch Adam's from the same moments, and the RMS gradient."""
    ratios, rms = [], []
    for group in opt.param_groups:
        b2, eps = group["betas"][1], group["eps"]
        for p in group["params"]:
            st = opt.state[p]
            if not st:  # no gradient yet (a parameter the loss does not reach)
                continue
            v, t = st["exp_avg_sq"], float(st["step"])
            ratios.append(((v.sqrt() + eps * math.sqrt(1 - b2 ** t)) / (v + eps).sqrt()).reshape(-1))
            rms.append((v / (1 - b2 ** t)).sqrt().reshape(-1))
    return torch.cat(ratios).numpy(), torch.cat(rms).numpy()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", choices=("mlp", "emlp", "rpp"), default=["mlp", "emlp", "rpp"])
    ap.add_argument("--steps", nargs="+", type=int, default=[10, 100, 300], help="report after these steps")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if args.threads < 1 or min(args.steps) < 1:
        ap.error("--threads and --steps must be positive")
    torch.set_num_threads(args.threads)
    exp = get("windy_pendulum")
    grid = yaml.safe_load((ROOT / "grids/paper/windy_pendulum_objax_adam.yaml").read_text())
    G = O2eR3()
    print(f"{'model':6} {'step':>5} {'train mse':>10} {'share r<0.5':>12} {'median r':>9} {'median rms grad':>16}")
    for name in args.models:
        cfg = exp.validate({**grid["config"], "model": name, "seed": 0})
        torch.manual_seed(0)
        train = torch.as_tensor(original_split(cfg)[:cfg["n_train"]], dtype=torch.float32)
        ts = torch.arange(cfg["chunk_len"], dtype=torch.float32) * cfg["dt"]
        model = build_model(name, (4 * V)(G), Scalar(G), G, original_model_cfg(cfg), hamiltonian=True)
        opt = ObjaxAdam(model.parameters(), lr=cfg["lr"])
        for step in range(1, max(args.steps) + 1):
            err = ((flow(model, train[:, 0], ts, cfg["method"], cfg["rtol"]).transpose(0, 1) - train) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            (err + model.prior_penalty() / cfg["n_train"]).backward()
            opt.step()
            if step in args.steps:
                r, g = damping_and_rms(opt)
                print(f"{name:6} {step:5d} {float(err.detach()):10.3g} {np.mean(r < 0.5):12.2f} {np.median(r):9.2f} "
                      f"{np.median(g):16.2g}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
