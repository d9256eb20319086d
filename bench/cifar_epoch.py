"""Seconds per CIFAR-10 epoch of the cifar10 experiment's three networks on this machine.

The paper-scale CIFAR-10 runs are GPU jobs (grids/paper/cifar10.yaml); this sizes them on a CPU without
the data: RPPConvNet (alpha 2, the experiment's default) in fc / conv / rpp mode on random 32x32x3
batches of the experiment's batch size, each step the experiment's (forward, cross entropy plus the prior
penalty / 50,000, backward, SGD with momentum). A few warm-up steps, then the median of ``--repeats``
timed blocks of ``--steps`` steps; an epoch is 50,000 / batch steps (augmentation and evaluation not
included: they are a few percent of a step here).

    python bench/cifar_epoch.py                 # 2 threads
    python bench/cifar_epoch.py --threads 1 --steps 5
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "bench"]  # bench/queue.py

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from rpp.nn import RPPConvNet, prior_var_from_wd  # noqa: E402

N_TRAIN = 50_000


def step_seconds(mode: str, batch: int, steps: int, repeats: int, alpha: int) -> float:
    torch.manual_seed(0)
    var = lambda wd: prior_var_from_wd(wd, N_TRAIN)  # noqa: E731 - the experiment's decays
    net = RPPConvNet(3, 10, 32, alpha=alpha, mode=mode, equiv_prior_var=var(1e-4), basic_prior_var=var(1e-3))
    opt = torch.optim.SGD(net.parameters(), lr=0.1, momentum=0.9)
    x, y = torch.randn(batch, 3, 32, 32), torch.randint(0, 10, (batch,))

    def one():
        loss = F.cross_entropy(net(x), y) + net.prior_penalty() / N_TRAIN
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(2):
        one()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps):
            one()
        times.append((time.perf_counter() - t) / steps)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=128, help="the cifar10 experiment's batch size")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--alpha", type=int, default=2)
    args = ap.parse_args()
    if args.threads < 1:
        ap.error("--threads must be >= 1")
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    torch.set_num_threads(args.threads)
    per_epoch = -(-N_TRAIN // args.batch)
    print(f"CIFAR-10 training step, RPPConvNet alpha {args.alpha}, batch {args.batch}, {args.threads} thread(s), "
          f"{per_epoch} steps per epoch")
    print(f"{'model':6} {'params':>9} {'ms/step':>9} {'s/epoch':>9} {'vs conv':>8}")
    res = {}
    for mode in ("conv", "fc", "rpp"):
        res[mode] = step_seconds(mode, args.batch, args.steps, args.repeats, args.alpha)
    for mode in ("conv", "fc", "rpp"):
        n = sum(p.numel() for p in RPPConvNet(3, 10, 32, alpha=args.alpha, mode=mode).parameters())
        s = res[mode]
        print(f"{mode:6} {n:>9,} {1e3 * s:>9.1f} {s * per_epoch:>9.1f} {s / res['conv']:>7.2f}x")


if __name__ == "__main__":
    main()
