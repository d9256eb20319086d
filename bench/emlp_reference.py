"""Reference timings of emlp 1.0.3 (Finzi et al., JAX/objax), for side-by-side benchmarks.

Runs under the ISOLATED emlp virtual environment, never under rpp's (it does not import rpp):

    python3 -m venv /opt/emlp-venv
    /opt/emlp-venv/bin/pip install -r bench/emlp-requirements.txt
    /opt/emlp-venv/bin/pip install --no-deps emlp==1.0.3
    /opt/emlp-venv/bin/python bench/emlp_reference.py --case inertia_build [--threads 2]

Prints ONE JSON line: {"case", "ok", "time" (the headline number, seconds), ..., "threads",
"peak_mb", "versions"}; on failure {"ok": false, "error": ...} and exit status 1.

Cases
  inertia_build        EMLP(5*Scalar+5*V -> V**2, O(3), ch=384, num_layers=3) construction (objax)
  inertia_step         median Adam step (objax.Jit of GradValues + Adam, lr 3e-3) at batch 500, MSE,
                       after warm-up (the first, compiling call is reported as first_step_s)
  inertia_torch_build  the same network with emlp.nn.pytorch (JAX computes the projectors underneath)
  inertia_torch_step   median torch.optim.Adam step of it at batch 500
  pendulum_build       EMLPH(4*V -> Scalar, O2eR3, ch=128, num_layers=3) construction (objax)
  pendulum_step        median Adam step at batch 500 of the HNN loss mean((J grad H(z) - dz)^2)
                       (double backward), as rpp's bench/train_step.py does for its pendulum
  basis_s5_t2t2        (T(2)>>T(2))(S(5)).equivariant_basis()   (dim 15)
  basis_o3_tp --p P    T(P)(O(3)).equivariant_basis() (invariants of rank-P tensors)
  basis_s5_tp --p P    T(P)(S(5)).equivariant_basis()
  basis_o3_tp / basis_s5_tp without --p: P = 0..6, each in its own subprocess capped at --cap
                       seconds; "times" maps P to seconds or null (timed out / failed)

Every case runs in a fresh process, so emlp's in-memory solution cache (Rep.solcache) starts empty:
times are "cold", including JAX compilation, which is what a user pays (emlp has no disk cache).

Threads (for a fair run on this 2-core machine): --threads N (default 2) sets, before numpy/jax load,
OMP_NUM_THREADS = OPENBLAS_NUM_THREADS = MKL_NUM_THREADS = N and, for N == 1,
XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" (XLA's CPU backend
otherwise uses one Eigen thread per core, i.e. 2 here); torch.set_num_threads(N) for the torch cases.
JAX_PLATFORMS=cpu. Float32 throughout (JAX's default).

Compatibility shim: emlp 1.0.3's SwapMatrix still calls jax.ops.index_update / jax.ops.index, which
jax removed in 0.3.2 (and jaxlib for Python 3.11 starts at 0.4.13); we restore them as thin wrappers
over x.at[idx].set(y). No case here reaches SwapMatrix; the shim only keeps emlp importable-complete.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

CASES = ("inertia_build", "inertia_step", "inertia_torch_build", "inertia_torch_step",
         "pendulum_build", "pendulum_step", "basis_s5_t2t2", "basis_o3_tp", "basis_s5_tp")


def _set_threads(n: int) -> None:
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[k] = str(n)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.environ["TF_CPP_MIN_LOG_LEVEL"] = "3"
    if n == 1:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                   " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1").strip()


def _import_emlp():
    import jax
    import jax.numpy as jnp
    if not hasattr(jax.ops, "index_update"):  # removed in jax 0.3.2; used by emlp's SwapMatrix only
        jax.ops.index = jnp.index_exp
        jax.ops.index_update = lambda x, idx, y: jnp.asarray(x).at[idx].set(y)
    import emlp  # noqa: F401
    import emlp.nn  # noqa: F401
    return emlp


def _versions() -> dict:
    out = {}
    for mod in ("emlp", "jax", "jaxlib", "objax", "numpy", "scipy", "torch"):
        m = sys.modules.get(mod)
        if m is not None:
            out[mod] = getattr(m, "__version__", "?")
    return out


def _median_steps(step, steps: int, warmup: int) -> tuple[float, float, list]:
    t = time.perf_counter()
    step()
    first = time.perf_counter() - t
    for _ in range(max(0, warmup - 1)):
        step()
    ts = []
    for _ in range(steps):
        t = time.perf_counter()
        step()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), first, ts


def _built(make) -> tuple:
    """(objax model, its build time and parameter count)."""
    t = time.perf_counter()
    model = make()
    build = time.perf_counter() - t
    return model, {"build_s": build, "params": int(sum(v.value.size for v in model.vars().values()))}


def _random_batch(bs: int, *dims: int) -> tuple:
    """Fixed-seed float32 standard-normal arrays of shape (bs, d), one per d."""
    import numpy as np
    import jax.numpy as jnp
    rng = np.random.default_rng(0)
    return tuple(jnp.asarray(rng.standard_normal((bs, d)), dtype=jnp.float32) for d in dims)


def _inertia_objax(bs: int, steps: int, warmup: int, train: bool) -> dict:
    import emlp.nn as enn
    from emlp.groups import O
    from emlp.reps import Scalar, V
    model, res = _built(lambda: enn.EMLP(5 * Scalar + 5 * V, V ** 2, O(3), ch=384, num_layers=3))
    if not train:
        return dict(res, time=res["build_s"])
    x, y = _random_batch(bs, 20, 9)

    def loss(x, y):
        return ((model(x) - y) ** 2).mean()

    return dict(res, **_objax_train(model, loss, (x, y), steps, warmup))


def _objax_train(model, loss, batch, steps: int, warmup: int) -> dict:
    """emlp's own trainer pattern: objax.Jit(GradValues + Adam update)."""
    import objax
    opt = objax.optimizer.Adam(model.vars())
    gv = objax.GradValues(loss, model.vars())

    @objax.Function.with_vars(model.vars() + opt.vars())
    def train_op(*b):
        g, v = gv(*b)
        opt(3e-3, g)
        return v

    train_op = objax.Jit(train_op)

    def step():
        train_op(*batch)[0].block_until_ready()

    med, first, ts = _median_steps(step, steps, warmup)
    return {"time": med, "step_s": med, "first_step_s": first, "steps": ts}


def _pendulum(bs: int, steps: int, warmup: int, train: bool) -> dict:
    import jax
    import jax.numpy as jnp
    import emlp.nn as enn
    from emlp.groups import O2eR3
    from emlp.reps import Scalar, V
    model, res = _built(lambda: enn.EMLPH(4 * V, Scalar, O2eR3(), ch=128, num_layers=3))
    if not train:
        return dict(res, time=res["build_s"])
    z, dz = _random_batch(bs, 12, 12)

    def loss(z, dz):
        g = jax.grad(lambda zz: model.H(zz))(z)  # H sums over the batch: per-sample gradients
        dq, dp = g[:, :6], g[:, 6:]
        f = jnp.concatenate([dp, -dq], axis=1)  # J grad H
        return ((f - dz) ** 2).mean()

    return dict(res, **_objax_train(model, loss, (z, dz), steps, warmup))


def _inertia_torch(bs: int, steps: int, warmup: int, train: bool, threads: int) -> dict:
    import torch
    torch.set_num_threads(threads)
    import emlp.nn.pytorch as tnn
    from emlp.groups import O
    from emlp.reps import Scalar, V
    t = time.perf_counter()
    model = tnn.EMLP(5 * Scalar + 5 * V, V ** 2, O(3), ch=384, num_layers=3)
    build = time.perf_counter() - t
    res = {"build_s": build, "params": int(sum(p.numel() for p in model.parameters()))}
    if not train:
        return dict(res, time=build)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(bs, 20, generator=gen)
    y = torch.randn(bs, 9, generator=gen)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)

    def step():
        opt.zero_grad(set_to_none=True)
        loss = (model(x) - y).pow(2).mean()
        loss.backward()
        opt.step()

    med, first, ts = _median_steps(step, steps, warmup)
    return dict(res, time=med, step_s=med, first_step_s=first, steps=ts)


def _basis(rep_fn) -> dict:
    t = time.perf_counter()
    Q = rep_fn().equivariant_basis()
    shape = tuple(int(s) for s in Q.shape)
    dt = time.perf_counter() - t
    return {"time": dt, "shape": shape, "dim": shape[-1] if len(shape) == 2 else None}


def _sweep(case: str, args) -> dict:
    """Run case --p P for P = 0..pmax, each in a fresh subprocess capped at args.cap seconds."""
    times, dims, errors = {}, {}, {}
    for p in range(args.pmax + 1):
        cmd = [sys.executable, os.path.abspath(__file__), "--case", case, "--p", str(p),
               "--threads", str(args.threads)]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=args.cap)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            times[p], dims[p] = (r["time"], r.get("dim")) if r.get("ok") else (None, None)
            if not r.get("ok"):
                errors[p] = r.get("error")
        except subprocess.TimeoutExpired:
            times[p], dims[p], errors[p] = None, None, f"timeout > {args.cap} s"
        except Exception as e:  # noqa: BLE001
            times[p], dims[p], errors[p] = None, None, repr(e)
        if times[p] is None:  # larger P only gets slower
            break
    return {"times": times, "dims": dims, "errors": errors, "cap_s": args.cap,
            "time": sum(v for v in times.values() if v is not None)}


def run_case(args) -> dict:
    case = args.case
    if case in ("basis_o3_tp", "basis_s5_tp") and args.p is None:
        return _sweep(case, args)
    _import_emlp()
    from emlp.groups import O, S
    from emlp.reps import T
    if case == "inertia_build":
        return _inertia_objax(args.batch, args.steps, args.warmup, train=False)
    if case == "inertia_step":
        return _inertia_objax(args.batch, args.steps, args.warmup, train=True)
    if case == "inertia_torch_build":
        return _inertia_torch(args.batch, args.steps, args.warmup, False, args.threads)
    if case == "inertia_torch_step":
        return _inertia_torch(args.batch, args.steps, args.warmup, True, args.threads)
    if case == "pendulum_build":
        return _pendulum(args.batch, args.steps, args.warmup, train=False)
    if case == "pendulum_step":
        return _pendulum(args.batch, args.steps, args.warmup, train=True)
    if case == "basis_s5_t2t2":
        return _basis(lambda: (T(2) >> T(2))(S(5)))
    if case == "basis_o3_tp":
        return dict(_basis(lambda: T(args.p)(O(3))), p=args.p)
    if case == "basis_s5_tp":
        return dict(_basis(lambda: T(args.p)(S(5))), p=args.p)
    raise SystemExit(f"unknown case {case!r}; choose from {', '.join(CASES)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", required=True, choices=CASES)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--steps", type=int, default=10, help="timed steps (median reported)")
    ap.add_argument("--warmup", type=int, default=2, help="warm-up steps incl. the compiling first one")
    ap.add_argument("--p", type=int, default=None, help="tensor rank for basis_*_tp")
    ap.add_argument("--pmax", type=int, default=6, help="largest rank of a basis_*_tp sweep")
    ap.add_argument("--cap", type=float, default=120.0, help="seconds per rank in a basis_*_tp sweep")
    args = ap.parse_args()
    _set_threads(args.threads)
    import logging
    logging.disable(logging.WARNING)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    try:
        res = dict({"case": args.case, "ok": True}, **run_case(args))
        rc = 0
    except Exception as e:  # noqa: BLE001
        res, rc = {"case": args.case, "ok": False, "error": f"{type(e).__name__}: {e}"}, 1
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    res.update(threads=args.threads, peak_mb=peak / 1024, extra_mb=(peak - base) / 1024, versions=_versions())
    print(json.dumps(res))
    sys.exit(rc)


if __name__ == "__main__":
    main()
