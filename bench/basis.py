"""Benchmark: time to build every equivariant basis of the paper's networks, cold and warm cache.

    python bench/basis.py            # table of cold / warm times and peak RSS (each run in a fresh process)

Cold = empty disk cache, fresh process; warm = a second fresh process reading the disk cache.
Networks (emlp-style EMLP): Linear(rep_in, gated(h)), (num_layers - 1) x Linear(h, gated(h)),
Linear(h, rep_out) with h = uniform_rep(ch, G) and gated(h) = h + one Scalar per non-scalar component.
The bilinear layer needs no solver bases in rpp.nn (it is built from the hidden rep's components).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the script's own folder (bench/) must not shadow the standard library (bench/queue.py exists)
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]
sys.path.insert(0, ROOT)


def _cases():
    from rpp.groups import O, S, O2eR3
    from rpp.reps import Scalar, V, T, uniform_rep
    from tests.zoo import MUJOCO

    def gated(h):
        return h + sum(1 for a, _, _ in h.components() if not a.is_scalar) * Scalar(h.G)

    def emlp_layers(G, rin, rout, ch, layers=3):
        h = uniform_rep(ch, G)
        rin, rout = rin(G), rout(G)
        return [(rin, gated(h))] + [(h, gated(h))] * (layers - 1) + [(h, rout)]

    cases = {
        "inertia O(3) ch384 x3": lambda: emlp_layers(O(3), 5 * Scalar + 5 * V, V ** 2, 384),
        "pendulum O2eR3 ch128 x3": lambda: emlp_layers(O2eR3(), 4 * V, Scalar, 128),
    }
    for env, (G, rs, ra) in MUJOCO.items():
        def mk(G=G, rs=rs, ra=ra):
            atoms = []
            for r in (rs, ra):
                for a, _ in r.component_indices():
                    if a not in atoms:
                        atoms.append(a)
            per = max(1, 256 // sum(a.size() for a in atoms))
            h = sum((per * a for a in atoms), 0 * Scalar(G))
            return [(rs, h), (h, h), (h, ra)]
        cases[f"mujoco {env} h~256"] = mk
    for gname, G in (("O(3)", O(3)), ("S(5)", S(5))):
        for p in range(7):
            cases[f"T({p}) inv {gname}"] = (lambda G=G, p=p: [(None, T(p)(G))])
    return cases


def worker(name: str) -> None:
    import resource
    import torch
    torch.set_num_threads(1)
    from rpp.reps import hom_blocks, invariant_blocks
    from rpp.reps import cache
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    layers = _cases()[name]()
    n_params = 0
    for rin, rout in layers:
        blocks = invariant_blocks(rout) if rin is None else hom_blocks(rin, rout)
        n_params += sum(b.n_params for b in blocks)
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"time": dt, "params": n_params, "peak_mb": peak / 1024, "extra_mb": (peak - base) / 1024,
                      "solved": cache.stats["solved"], "disk_hits": cache.stats["disk_hits"]}))


def run(name: str, cache_dir: str) -> dict:
    env = dict(os.environ, RPP_CACHE_DIR=cache_dir, OMP_NUM_THREADS="1", PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, "-c", f"import runpy, sys; sys.argv = ['basis', '--worker', {name!r}]; "
                          f"runpy.run_path({os.path.abspath(__file__)!r}, run_name='__main__')"],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    if out.returncode:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    try:
        import emlp  # noqa: F401
        have_emlp = True
    except Exception:
        have_emlp = False
    print(f"{'case':28s} {'free params':>11s} {'cold s':>8s} {'warm s':>8s} {'solved':>6s} {'peak RSS MB':>11s} {'+MB':>6s}")
    for name in _cases():
        with tempfile.TemporaryDirectory() as d:
            cold = run(name, d)
            warm = run(name, d)
        print(f"{name:28s} {cold['params']:11d} {cold['time']:8.3f} {warm['time']:8.3f} {cold['solved']:6d} "
              f"{cold['peak_mb']:11.0f} {cold['extra_mb']:6.0f}")
    if not have_emlp:
        print("\nemlp is not installed (it needs old jax/numpy<2); reference: emlp 1.0.3 took 65 s to build the "
              "O(3) inertia EMLP (ch 384, 3 layers) and 2.7 s for Hom(T2, T2) under S(5) on this machine type "
              "(/work/shared/notes/anchors.md).")


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--worker":
        worker(sys.argv[2])
    else:
        main()
