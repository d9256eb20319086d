"""Training-step time of MLP vs EMLP vs RPP-EMLP (vs emlp when installed), side by side in one run.

Problems (the paper's):
  inertia   O(3), rep_in 5*Scalar + 5*V, rep_out V**2, ch 384, 3 layers, MSE loss
  pendulum  O2eR3, rep_in 4*V (2 positions + 2 momenta), scalar Hamiltonian head, ch 128,
            3 layers; the step includes the HNN vector field J grad H(z) and its MSE (double backward)
Each step: forward, loss (+ prior penalty for RPP), backward, Adam update (fused), batch 500.
Prints the median of N steps after warm-up (the models' steps interleaved round-robin, so load on
a shared machine hits them alike), the ratios EMLP/MLP and RPP/EMLP, emlp 1.0.3's step time when
its isolated venv exists (bench/emlp_reference.py, a separate process), and the peak memory (RSS
high-water mark, in a fresh subprocess, with an empty and with a warm basis cache) to build the
inertia RPP-EMLP.

    python bench/train_step.py [--steps 30] [--warmup 3] [--threads 1] [--no-emlp]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

# bench/ holds scripts whose names shadow the standard library (bench/queue.py): run from the repo root
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]
sys.path.insert(0, os.path.dirname(_HERE))

import torch  # noqa: E402


def _models(problem: str):
    from rpp.groups import O, O2eR3
    from rpp.nn import EMLP, EMLPH, MLP, MLPH, RPPEMLP, RPPEMLPH
    from rpp.reps import Scalar, V

    if problem == "inertia":
        G, rin, rout, ch = O(3), 5 * Scalar + 5 * V, V ** 2, 384
        return G, rin(G), rout(G), {
            "MLP": lambda: MLP(rin, rout, G, ch=ch, num_layers=3),
            "EMLP": lambda: EMLP(rin, rout, G, ch=ch, num_layers=3),
            "RPP-EMLP": lambda: RPPEMLP(rin, rout, G, ch=ch, num_layers=3),
        }
    G, rin, ch = O2eR3(), 4 * V, 128
    return G, rin(G), Scalar(G), {
        "MLP": lambda: MLPH(rin, 1, G, ch=ch, num_layers=3),
        "EMLP": lambda: EMLPH(rin, Scalar, G, ch=ch, num_layers=3),
        "RPP-EMLP": lambda: RPPEMLPH(rin, Scalar, G, ch=ch, num_layers=3),
    }


def _step_fn(problem: str, model, rin, rout, bs: int):
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(bs, rin.size(), generator=gen)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3, fused=True)
    penalty = getattr(model, "prior_penalty", None)
    if problem == "inertia":
        y = torch.randn(bs, rout.size(), generator=gen)

        def loss_fn():
            return (model(x) - y).pow(2).mean()
    else:
        dz = torch.randn(bs, rin.size(), generator=gen)

        def loss_fn():
            return (model.dynamics(x, create_graph=True) - dz).pow(2).mean()

    def step():
        opt.zero_grad(set_to_none=True)
        loss = loss_fn()
        if penalty is not None:
            loss = loss + penalty() / 1000
        loss.backward()
        opt.step()
        return loss

    return step


def time_interleaved(steppers: dict, steps: int, warmup: int) -> dict:
    """Median step time of each stepper, run round-robin so that load changes on a shared machine
    hit all models alike."""
    for step in steppers.values():
        for _ in range(warmup):
            step()
    ts: dict = {k: [] for k in steppers}
    for _ in range(steps):
        for k, step in steppers.items():
            t = time.perf_counter()
            step()
            ts[k].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in ts.items()}


def emlp_step(problem: str, threads: int, steps: int = 5, cap: float = 600.0) -> dict | None:
    """emlp 1.0.3's (JAX/objax) step time for the same problem, from bench/emlp_reference.py run in its
    isolated venv ($EMLP_PYTHON, else /opt/emlp-venv/bin/python); None when that venv is absent.
    A separate process (emlp needs numpy<2 and an old jax), so not interleaved with the rpp models."""
    py = os.environ.get("EMLP_PYTHON") or "/opt/emlp-venv/bin/python"
    if not os.path.exists(py):
        return None
    root = os.path.dirname(_HERE)
    cmd = [py, os.path.join(_HERE, "emlp_reference.py"), "--case", f"{problem}_step", "--threads", str(threads),
           "--steps", str(steps), "--warmup", "2"]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "XLA_FLAGS")}
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=cap, env=env, cwd=root)
        return json.loads(out.stdout.strip().splitlines()[-1])
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": f"timed out after {cap:.0f} s"}
    except Exception as e:  # noqa: BLE001
        return {"ok": False, "error": f"{type(e).__name__}: {e}"}


def peak_build_memory(cold: bool) -> dict:
    """Build the inertia RPP-EMLP in a fresh process; report its RSS high-water mark (MB). ``cold``:
    with an empty basis cache (every equivariant basis solved), else with the user's cache."""
    code = (
        "import resource, time, torch\n"
        "torch.set_num_threads(1)\n"
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "from rpp.groups import O\n"
        "from rpp.reps import Scalar, V\n"
        "from rpp.nn import RPPEMLP\n"
        "after_import = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "t = time.perf_counter()\n"
        "G = O(3)\n"
        "m = RPPEMLP(5 * Scalar + 5 * V, V ** 2, G, ch=384, num_layers=3)\n"
        "dt = time.perf_counter() - t\n"
        "peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "import json; print(json.dumps({'peak_mb': peak / 1024, 'after_import_mb': after_import / 1024,"
        " 'build_s': dt, 'params': sum(p.numel() for p in m.parameters())}))\n"
    )
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, RPP_CACHE_DIR=tmp) if cold else dict(os.environ)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                             cwd=os.path.dirname(_HERE), env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--problems", nargs="+", default=["inertia", "pendulum"], choices=["inertia", "pendulum"])
    ap.add_argument("--no-emlp", action="store_true", help="skip the emlp reference (minutes: it builds in ~1 min)")
    args = ap.parse_args()
    if args.threads < 1:
        ap.error("--threads must be >= 1")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    print(f"torch {torch.__version__}, {args.threads} threads, batch {args.batch}, "
          f"median of {args.steps} steps after {args.warmup} warm-up")
    for problem in args.problems:
        G, rin, rout, builders = _models(problem)
        steppers, info = {}, {}
        for name, build in builders.items():
            t = time.perf_counter()
            model = build()
            info[name] = (time.perf_counter() - t, sum(p.numel() for p in model.parameters()))
            steppers[name] = _step_fn(problem, model, rin, rout, args.batch)
        times = time_interleaved(steppers, args.steps, args.warmup)
        for name in builders:
            print(f"  {problem:9s} {name:9s} step {times[name] * 1e3:8.1f} ms   build {info[name][0]:6.2f} s   "
                  f"params {info[name][1]}")
        res = None if args.no_emlp else emlp_step(problem, args.threads)
        e = res.get("time") if res and res.get("ok") else None
        if res is None:
            note = "skipped (no emlp venv; see bench/emlp_reference.py)" if not args.no_emlp else "skipped (--no-emlp)"
        elif e is None:
            note = f"failed: {res.get('error')}"
        else:
            note = f"{e * 1e3:8.1f} ms   (emlp 1.0.3, separate process)"
        print(f"  {problem:9s} emlp      step {note}")
        print(f"  {problem:9s} ratios: EMLP/MLP = {times['EMLP'] / times['MLP']:.2f}   "
              f"RPP/EMLP = {times['RPP-EMLP'] / times['EMLP']:.2f}"
              + (f"   emlp/EMLP = {e / times['EMLP']:.0f}" if e is not None else ""))
    for cold in (True, False):
        mem = peak_build_memory(cold)
        print(f"  build inertia RPP-EMLP (fresh process, {'empty' if cold else 'warm'} basis cache): "
              f"peak RSS {mem['peak_mb']:.0f} MB (after imports {mem['after_import_mb']:.0f} MB), "
              f"{mem['build_s']:.2f} s, {mem['params']} params")


if __name__ == "__main__":
    main()
