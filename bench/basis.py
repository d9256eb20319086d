"""Benchmark: time to build every equivariant basis of the paper's networks, cold and warm cache.

    python bench/basis.py            # table of cold / warm times and peak RSS (each run in a fresh process)
    python bench/basis.py --no-emlp  # rpp only
    python bench/basis.py --only inertia pendulum   # cases whose name contains any of these words

Side by side with emlp 1.0.3 (Finzi et al.) when its isolated venv exists: $EMLP_PYTHON, else
/opt/emlp-venv/bin/python (create it as bench/emlp-requirements.txt says). Each emlp case runs in a
fresh subprocess of bench/emlp_reference.py right after ours, so both are measured in the same run;
the table adds emlp's seconds and the ratio emlp / rpp-cold (emlp has no disk cache: its every run is
cold). Threads: our worker runs 1 thread (OMP_NUM_THREADS=1, torch 1 thread); emlp gets the same
(EMLP_THREADS=1: OMP/OpenBLAS 1 thread, XLA_FLAGS single-threaded Eigen) unless EMLP_THREADS says
otherwise. EMLP_CAP (default 120) caps each emlp case in seconds; a T(p) sweep stops at its first
timeout. The "rpp.nn ... build" rows time the whole network construction, as emlp's build rows do
(bases, projectors/bias, init); the other inertia/pendulum rows time only solving the layer bases.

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

    def nn_build(kind, G, rin, rout, ch):
        import rpp.nn
        return getattr(rpp.nn, kind)(rin, rout, G, ch=ch, num_layers=3)

    cases = {
        "inertia O(3) ch384 x3": lambda: emlp_layers(O(3), 5 * Scalar + 5 * V, V ** 2, 384),
        "inertia rpp.nn.EMLP build": lambda: nn_build("EMLP", O(3), 5 * Scalar + 5 * V, V ** 2, 384),
        "pendulum O2eR3 ch128 x3": lambda: emlp_layers(O2eR3(), 4 * V, Scalar, 128),
        "pendulum rpp.nn.EMLPH build": lambda: nn_build("EMLPH", O2eR3(), 4 * V, Scalar, 128),
        "Hom(T2,T2) S(5)": lambda: [(T(2)(S(5)), T(2)(S(5)))],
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
    if isinstance(layers, torch.nn.Module):  # a whole rpp.nn network
        n_params = sum(p.numel() for p in layers.parameters())
        layers = []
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


# our case -> bench/emlp_reference.py arguments (None: no emlp counterpart)
def _emlp_args(name: str) -> list[str] | None:
    if name.startswith("inertia"):
        return ["--case", "inertia_build"]
    if name.startswith("pendulum"):
        return ["--case", "pendulum_build"]
    if name == "Hom(T2,T2) S(5)":
        return ["--case", "basis_s5_t2t2"]
    if " inv " in name:
        p = name[name.index("(") + 1:name.index(")")]
        return ["--case", "basis_o3_tp" if name.endswith("O(3)") else "basis_s5_tp", "--p", p]
    return None


def emlp_python() -> str | None:
    py = os.environ.get("EMLP_PYTHON") or "/opt/emlp-venv/bin/python"
    return py if os.path.exists(py) else None


def run_emlp(py: str, args: list[str], threads: int, cap: float) -> dict:
    cmd = [py, os.path.join(ROOT, "bench", "emlp_reference.py"), *args, "--threads", str(threads)]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "XLA_FLAGS")}
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=cap, env=env, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": f"> {cap:.0f} s", "timeout": True}
    try:
        return json.loads(out.stdout.strip().splitlines()[-1])
    except Exception:  # noqa: BLE001
        return {"ok": False, "error": (out.stderr.strip().splitlines() or ["no output"])[-1][:200]}


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-emlp", action="store_true", help="skip the emlp reference even if it is installed")
    ap.add_argument("--only", nargs="+", default=None, help="run the cases whose name contains any of these")
    args = ap.parse_args()
    unknown = [w for w in args.only or [] if not any(w in name for name in _cases())]
    if unknown:
        ap.error(f"--only {' '.join(unknown)}: no case matches (cases: {', '.join(_cases())})")
    py = None if args.no_emlp else emlp_python()
    threads = int(os.environ.get("EMLP_THREADS", "1"))
    cap = float(os.environ.get("EMLP_CAP", "120"))
    if py:
        print(f"emlp reference: {py} bench/emlp_reference.py, {threads} thread(s), cap {cap:.0f} s per case")
    hdr = (f"{'case':28s} {'free params':>11s} {'cold s':>8s} {'warm s':>8s} {'solved':>6s} "
           f"{'peak RSS MB':>11s} {'+MB':>6s}")
    print(hdr + (f" {'emlp s':>8s} {'emlp/cold':>9s} {'emlp MB':>8s}" if py else ""))
    timed_out: set[str] = set()  # emlp T(p) sweeps stop at their first timeout
    memo: dict[tuple, dict] = {}  # the two inertia (pendulum) rows share one emlp build
    for name in _cases():
        if args.only and not any(w in name for w in args.only):
            continue
        with tempfile.TemporaryDirectory() as d:
            cold = run(name, d)
            warm = run(name, d)
        line = (f"{name:28s} {cold['params']:11d} {cold['time']:8.3f} {warm['time']:8.3f} {cold['solved']:6d} "
                f"{cold['peak_mb']:11.0f} {cold['extra_mb']:6.0f}")
        ea = _emlp_args(name) if py else None
        if ea is not None:
            sweep = ea[1] if "--p" in ea else None
            if sweep in timed_out:
                line += f" {'skipped':>8s}  (emlp took > {cap:.0f} s at a lower rank)"
            else:
                if tuple(ea) not in memo:
                    memo[tuple(ea)] = run_emlp(py, ea, threads, cap)
                e = memo[tuple(ea)]
                if e.get("ok"):
                    line += f" {e['time']:8.3f} {e['time'] / max(cold['time'], 1e-9):9.1f} {e['peak_mb']:8.0f}"
                    if e.get("dim") is not None and e["dim"] != cold["params"]:
                        line += f"  (emlp dim {e['dim']} != ours!)"
                else:
                    line += f" {'failed':>8s}  ({e.get('error')})"
                    if e.get("timeout") and sweep:
                        timed_out.add(sweep)
        print(line, flush=True)
    if args.no_emlp:
        print("\nemlp reference disabled (--no-emlp).")
    elif not py:
        print("\nemlp reference skipped: create its isolated venv to compare side by side (see "
              "bench/emlp-requirements.txt):\n  python3 -m venv /opt/emlp-venv && /opt/emlp-venv/bin/pip install "
              "-r bench/emlp-requirements.txt && /opt/emlp-venv/bin/pip install --no-deps emlp==1.0.3\n"
              "or point EMLP_PYTHON at such a python. Last measured (anchors.md): emlp 1.0.3 took 65 s to build "
              "the O(3) inertia EMLP (ch 384, 3 layers) and 2.7 s for Hom(T2, T2) under S(5) on this machine type.")


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--worker":
        worker(sys.argv[2])
    else:
        main()
