"""k RPP-EMLPs of one architecture: evaluated one by one against rpp.nn.stacked_forward (one batched
network), forward + backward and forward alone, for SAC's Hopper critic and the inertia RPP-EMLP.

Not a pass/fail test: it prints each case's median time per call and the ratio loop / stacked (above 1:
stacking is faster). The two ways alternate within each round, so load on a shared machine hits both.

Examples:
  python bench/stacked_forward.py                   # k = 2, 4, 8 at 1 thread
  python bench/stacked_forward.py --threads 2 --k 2
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ holds queue.py, which would shadow the standard library's queue (torch imports it)
sys.path = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import torch  # noqa: E402

from rpp.nn import RPPEMLP, stacked_forward  # noqa: E402


def networks(case: str, k: int) -> tuple[list[RPPEMLP], int]:
    if case == "hopper_critic":
        from rpp.reps import Scalar
        from rpp.rl import symmetries

        sym = symmetries.get("Hopper-v5")
        nets = [RPPEMLP(sym.state_rep + sym.action_rep, Scalar, sym.group, ch=sym.middle_rep, num_layers=2)
                for _ in range(k)]
        return nets, 256
    from rpp.groups import O
    from rpp.reps import Scalar, V

    return [RPPEMLP(5 * Scalar + 5 * V, V ** 2, O(3), ch=384, num_layers=3) for _ in range(k)], 500


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 4, 8], help="networks evaluated together")
    ap.add_argument("--cases", nargs="+", default=["hopper_critic", "inertia"], choices=["hopper_critic", "inertia"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args(argv)
    if args.rounds < 1 or any(k < 1 for k in args.k) or args.threads < 1:
        ap.error("--rounds, --k and --threads must be >= 1")
    torch.set_num_threads(args.threads)
    print(f"{args.threads} thread(s), median of {args.rounds} rounds; ratio = one by one / stacked (> 1: stacked is faster)")
    print(f"{'case':<14} {'k':>3} {'batch':>6} {'fwd+bwd loop':>13} {'stacked':>9} {'ratio':>6} {'fwd loop':>9} {'stacked':>9} {'ratio':>6}")
    for case in args.cases:
        for k in args.k:
            nets, batch = networks(case, k)
            x = torch.randn(batch, int(nets[0].rep_in.size()))
            ways = {"loop": lambda z: torch.stack([n(z) for n in nets]), "stacked": lambda z: stacked_forward(nets, z)}
            times: dict[tuple[str, bool], list[float]] = {(w, g): [] for w in ways for g in (True, False)}
            for r in range(args.rounds + 2):  # two warm-up rounds
                for (w, grad), ts in times.items():
                    f = ways[w]
                    t = time.perf_counter()
                    if grad:
                        f(x).sum().backward()
                    else:
                        with torch.no_grad():
                            f(x)
                    if r >= 2:
                        ts.append(time.perf_counter() - t)
            med = {key: statistics.median(v) * 1e3 for key, v in times.items()}
            print(f"{case:<14} {k:>3} {batch:>6} {med['loop', True]:>10.2f} ms {med['stacked', True]:>6.2f} ms "
                  f"{med['loop', True] / med['stacked', True]:>5.2f}x {med['loop', False]:>6.2f} ms "
                  f"{med['stacked', False]:>6.2f} ms {med['loop', False] / med['stacked', False]:>5.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
