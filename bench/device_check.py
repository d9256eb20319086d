"""Do the networks work on a GPU, and how fast are they there? A prepared check for a lent device.

1. Correctness, float64: for each model of bench/train_step.py (inertia MLP/EMLP/RPP-EMLP, pendulum
   HNNs), the same weights on the CPU and on the device give the same outputs, the same Hamiltonian
   vector field and the same parameter gradients of one training loss (relative error < 1e-9).
2. Speed, float32: training-step time on the device, MLP vs EMLP vs RPP-EMLP interleaved as in
   bench/train_step.py (synchronised), at batch 500 and 5000.
3. SAC (mujoco_sac's agents, Hopper-v5 and Ant-v5; skipped without gymnasium/mujoco): in float64 the
   same weights on the CPU and the device give the same actor means and stds, twin-critic values (the
   RPP critics stacked, rpp.nn.stacked) and gradients of a sampling-free actor + critic loss; then one
   update's time on the device per model at batch 256, float32 (bench/sac_update.py's numbers there).

Exits 1 if a correctness check fails. Without CUDA it says so and runs the CPU half only.

    python bench/device_check.py [--steps 20] [--device cuda]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]  # bench/queue.py shadows queue
sys.path.insert(0, os.path.dirname(_HERE))

import torch  # noqa: E402

from bench.sac_update import batch_for  # noqa: E402
from bench.train_step import _models  # noqa: E402


def _loss(problem: str, model, x, y):
    if problem == "inertia":
        out = model(x)
        return (out - y).pow(2).mean(), out
    out = model.dynamics(x, create_graph=True)
    return (out - y).pow(2).mean(), out


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm().clamp_min(1e-300))


def correctness(device: str) -> bool:
    ok = True
    for problem in ("inertia", "pendulum"):
        G, rin, rout, builders = _models(problem)
        gen = torch.Generator().manual_seed(0)
        x = torch.randn(64, rin.size(), generator=gen, dtype=torch.float64)
        y = torch.randn(64, rin.size() if problem == "pendulum" else rout.size(), generator=gen, dtype=torch.float64)
        for name, build in builders.items():
            torch.manual_seed(0)
            cpu = build().double()
            dev = build().double().to(device)
            dev.load_state_dict(cpu.state_dict())
            results = []
            for m, d in ((cpu, "cpu"), (dev, device)):
                m.zero_grad(set_to_none=True)
                loss, out = _loss(problem, m, x.to(d), y.to(d))
                loss.backward()
                grads = torch.cat([(torch.zeros_like(p) if p.grad is None else p.grad).reshape(-1) for p in m.parameters()])
                results.append((out.detach().cpu(), grads.cpu()))
            e_out, e_grad = _rel(results[1][0], results[0][0]), _rel(results[1][1], results[0][1])
            good = e_out < 1e-9 and e_grad < 1e-9
            ok &= good
            print(f"  {problem:9s} {name:9s} output rel err {e_out:.1e}   gradient rel err {e_grad:.1e}   "
                  f"{'ok' if good else 'MISMATCH'}")
    return ok


def speed(device: str, steps: int, batch: int) -> None:
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    for problem in ("inertia", "pendulum"):
        G, rin, rout, builders = _models(problem)
        steppers = {}
        for name, build in builders.items():
            model = build().to(device)
            opt = torch.optim.Adam(model.parameters(), lr=3e-3)
            x = torch.randn(batch, rin.size(), device=device)
            y = torch.randn(batch, rin.size() if problem == "pendulum" else rout.size(), device=device)

            def step(model=model, opt=opt, x=x, y=y):
                opt.zero_grad(set_to_none=True)
                _loss(problem, model, x, y)[0].backward()
                opt.step()
            steppers[name] = step
        for step in steppers.values():
            for _ in range(3):
                step()
        ts = {k: [] for k in steppers}
        for _ in range(steps):
            for k, step in steppers.items():
                sync()
                t = time.perf_counter()
                step()
                sync()
                ts[k].append(time.perf_counter() - t)
        med = {k: statistics.median(v) for k, v in ts.items()}
        print(f"  {problem:9s} batch {batch:5d}: " + "   ".join(f"{k} {v * 1e3:.2f} ms" for k, v in med.items())
              + f"   EMLP/MLP {med['EMLP'] / med['MLP']:.2f}   RPP/EMLP {med['RPP-EMLP'] / med['EMLP']:.2f}")


SAC_MODELS = ("mlp", "rpp_policy", "rpp_policy_critic")


def _sac_agent(model: str, env: str, device: str):
    from rpp.experiments import get
    from rpp.experiments.mujoco_sac import build_agent
    from rpp.rl import symmetries

    cfg = get("mujoco_sac").validate({"env": env, "model": model, "seed": 0})
    sym = symmetries.get(env, variant=cfg["variant"])
    return build_agent(cfg, sym, sym.obs_dim, sym.action_dim, device), sym


def sac_correctness(device: str) -> bool:
    ok = True
    for env in ("Hopper-v5", "Ant-v5"):
        for model in SAC_MODELS:
            torch.set_default_dtype(torch.float64)
            try:
                cpu, sym = _sac_agent(model, env, "cpu")
                dev, _ = _sac_agent(model, env, device)
            finally:
                torch.set_default_dtype(torch.float32)
            dev.load_state_dict(cpu.state_dict())
            gen = torch.Generator().manual_seed(0)
            obs = torch.randn(64, sym.obs_dim, generator=gen, dtype=torch.float64)
            act = torch.rand(64, sym.action_dim, generator=gen, dtype=torch.float64) * 2 - 1
            results = []
            for agent, d in ((cpu, "cpu"), (dev, device)):
                agent.zero_grad(set_to_none=True)
                o, a = obs.to(d), act.to(d)
                mean, std = agent.actor(o)
                q = agent.critic(o, a)
                loss = q.pow(2).mean() - agent.critic(o, torch.tanh(mean)).min(0).values.mean() + std.log().mean()
                loss.backward()
                params = list(agent.actor.parameters()) + list(agent.critic.parameters())
                grads = torch.cat([(torch.zeros_like(p) if p.grad is None else p.grad).reshape(-1) for p in params])
                results.append([t.detach().cpu() for t in (mean, std, q, grads)])
            errs = [_rel(b, a) for a, b in zip(*results)]
            good = max(errs) < 1e-9
            ok &= good
            print(f"  {env:11s} {model:17s} mean/std/Q rel err {max(errs[:3]):.1e}   gradient rel err {errs[3]:.1e}"
                  f"   {'ok' if good else 'MISMATCH'}")
    return ok


def sac_speed(device: str, steps: int) -> None:
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    agents = {m: _sac_agent(m, "Hopper-v5", device) for m in SAC_MODELS}
    batches = {}
    for m, (agent, sym) in agents.items():
        batches[m] = {k: v.to(device) for k, v in batch_for(sym.obs_dim, sym.action_dim, 256).items()}
        for _ in range(3):
            agent.update(batches[m])
    ts = {m: [] for m in agents}
    for _ in range(steps):
        for m, (agent, _) in agents.items():
            sync()
            t = time.perf_counter()
            agent.update(batches[m])
            sync()
            ts[m].append(time.perf_counter() - t)
    med = {m: statistics.median(v) for m, v in ts.items()}
    print("  Hopper-v5 batch 256: " + "   ".join(f"{m} {v * 1e3:.2f} ms" for m, v in med.items())
          + "   " + "   ".join(f"{m}/mlp {med['mlp'] / med[m]:.2f}x" for m in SAC_MODELS[1:]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    try:
        torch.device(args.device)
    except RuntimeError:
        ap.error(f"--device {args.device!r}: not a torch device")
    torch.set_num_threads(1)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print(f"torch {torch.__version__}: no CUDA device; checking the CPU path only")
        args.device = "cpu"
    else:
        name = torch.cuda.get_device_name() if args.device.startswith("cuda") else "cpu"
        print(f"torch {torch.__version__} on {name}")
    print("correctness (float64, CPU vs device):")
    ok = correctness(args.device)
    print("training step (float32):")
    for batch in (500, 5000):
        speed(args.device, args.steps, batch)
    try:
        import gymnasium  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError:
        print("SAC: skipped (no gymnasium / mujoco)")
        return 0 if ok else 1
    print("SAC networks (float64, CPU vs device):")
    ok &= sac_correctness(args.device)
    print("SAC update (float32, rates relative to our MLP: higher is faster):")
    sac_speed(args.device, args.steps)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
