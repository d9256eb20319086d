"""Would TF32 matrix products explain the paper's windy-pendulum MLP? The MLP energy under the original
protocol, trained once in float32 and once with every linear layer's operands rounded to TF32.

jax runs float32 matrix products in TF32 on Ampere GPUs unless told otherwise (10-bit mantissa, float32
accumulation), so the original's runs may have had it. Here the rounding is emulated: inputs and weights
of every ``F.linear`` (forward) and the incoming gradient (backward, to every order) are rounded to the
nearest TF32 value; the accumulation stays float32, as on the GPU. Prints both runs' val / test rollout
MSE and their ratio (same seed, same data split, same initialisation).

Examples:
  python bench/windy_tf32.py                  # seed 0, 1000 epochs (~10 min on one core)
  python bench/windy_tf32.py --seed 1 --epochs 200
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ holds queue.py, which would shadow the standard library's queue (torch imports it)
sys.path = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402


def to_tf32(x: torch.Tensor) -> torch.Tensor:
    """Round float32 to the nearest value with a 10-bit mantissa (ties away from zero)."""
    i = x.contiguous().view(torch.int32)
    return ((i + 0x1000) & ~0x1FFF).view(torch.float32)


class RoundTF32(torch.autograd.Function):
    """Identity that rounds its value, and its incoming gradient, to TF32 (differentiable to every order)."""

    @staticmethod
    def forward(ctx, x):  # type: ignore[override]
        return to_tf32(x)

    @staticmethod
    def backward(ctx, g):  # type: ignore[override]
        return RoundTF32.apply(g)


def run(model: str, seed: int, epochs: int, tf32: bool) -> dict[str, float]:
    from rpp.experiments import PrintLogger, get

    linear = F.linear
    if tf32:
        def rounded(x, w, b=None):
            return linear(RoundTF32.apply(x), RoundTF32.apply(w), b)
        F.linear = rounded
    try:
        exp = get("windy_pendulum")
        cfg = exp.validate({"model": model, "protocol": "original", "epochs": epochs, "seed": seed,
                            "checkpoint_every": 0, "equiv_prior_var": 100.0, "basic_prior_var": 10.0,
                            "eval_every": epochs})
        with tempfile.TemporaryDirectory() as tmp:
            return exp.run(cfg, PrintLogger(tmp, every=10**9))
    finally:
        F.linear = linear


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    if args.threads < 1:
        ap.error("--threads must be >= 1")
    if args.epochs < 1:
        ap.error("--epochs must be >= 1")
    torch.set_num_threads(args.threads)
    res = {name: run("mlp", args.seed, args.epochs, tf32) for name, tf32 in (("float32", False), ("tf32", True))}
    print(f"windy pendulum MLP, original protocol, seed {args.seed}, {args.epochs} epochs")
    for name, r in res.items():
        print(f"  {name:<8} val {r['val_mse']:.3g}  test {r['test_mse']:.3g}")
    print(f"  tf32 / float32: val {res['tf32']['val_mse'] / res['float32']['val_mse']:.2f}x, "
          f"test {res['tf32']['test_mse'] / res['float32']['test_mse']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
