"""Where one SAC update's time goes: its median time per model, the share of it spent in matrix
products, and the operator calls it makes (torch.profiler), on a random batch of 256 Hopper-v5 states.

A model whose update is mostly matrix products is bound by its arithmetic (only fewer FLOPs make it
faster); one with many small operator calls is bound by their overhead (fusing or batching them helps).
Not a pass/fail test; the models run interleaved so that load on a shared machine hits them alike.

Examples:
  python bench/sac_update.py                         # mlp, rpp_policy, rpp_policy_critic at 2 threads
  python bench/sac_update.py --threads 1 --models mlp rpp_policy_critic rpp_policy_critic+compile
  python bench/sac_update.py --batch 8                # the cost that does not grow with the batch
  python bench/sac_update.py --per-step --rounds 8 --updates 15   # per env step, as bench/sac.py's rates
  python bench/sac_update.py --models mlp mlp+torchstep rpp_policy rpp_policy+torchstep   # fused steps A/B
  python bench/sac_update.py --threads 1 --models rpp_policy rpp_policy+dense rpp_policy_critic rpp_policy_critic+dense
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

SUFFIXES = ("", "compile", "torchstep", "dense")  # MODEL+SUFFIX cases (agent_for)
MATMULS = {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::matmul"}


def agent_for(case: str, env: str):
    """The agent of ``case``: a model name, ``+compile`` for torch.compile'd RPP networks, ``+torchstep``
    for optimiser steps through torch's clip_grad_norm_ and Optimizer.step (the code before SAC's fused
    steps; the same numbers bit for bit), ``+dense`` for ``equiv_adam: dense`` (rpp.optim.ProjectedAdam)."""
    from rpp.experiments import get
    from rpp.experiments.mujoco_sac import build_agent
    from rpp.rl import symmetries
    from rpp.rl.envs import make

    exp = get("mujoco_sac")
    model, _, how = case.partition("+")
    cfg = exp.validate({"env": env, "model": model, "seed": 0, "compile": how == "compile",
                        "equiv_adam": "dense" if how == "dense" else "coefficients"})
    sym = symmetries.get(env, variant=cfg["variant"])
    probe = make(env, **sym.env_kwargs)
    obs_dim, action_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    probe.close()
    agent = build_agent(cfg, sym, obs_dim, action_dim, "cpu")
    if how == "torchstep":
        for fused in (agent.actor_step, agent.critic_step, agent.alpha_step):
            fused.fast = False
    elif how not in SUFFIXES:
        raise ValueError(f"unknown case suffix {how!r} in {case!r} ({', '.join(SUFFIXES[1:])})")
    return agent, obs_dim, action_dim


def batch_for(obs_dim: int, action_dim: int, n: int = 256) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {"obs": torch.randn(n, obs_dim, generator=g), "action": torch.rand(n, action_dim, generator=g) * 2 - 1,
            "reward": torch.randn(n, generator=g), "next_obs": torch.randn(n, obs_dim, generator=g),
            "terminated": torch.zeros(n)}


def env_step_ms(env_id: str, steps: int = 2000) -> float:
    """Milliseconds of one env step with random actions (resets included as they come)."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    env.close()
    return (time.perf_counter() - t) / steps * 1e3


def profile_share(agent, batch, updates: int) -> tuple[float, int]:
    """(share of self CPU time in matrix products, operator calls per update)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            agent.update(batch)
    events = [e for e in prof.key_averages() if e.key.startswith("aten::")]
    total = sum(e.self_cpu_time_total for e in events)
    mat = sum(e.self_cpu_time_total for e in events if e.key in MATMULS)
    return mat / total if total else float("nan"), round(sum(e.count for e in events) / updates)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("--models", nargs="+", default=["mlp", "rpp_policy", "rpp_policy_critic"],
                    help="models of mujoco_sac; MODEL+compile: its RPP networks torch.compile'd; "
                         "MODEL+torchstep: optimiser steps through torch's own calls")
    ap.add_argument("--env", default="Hopper-v5")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5, help="timed rounds per model (interleaved)")
    ap.add_argument("--updates", type=int, default=20, help="updates per round")
    ap.add_argument("--batch", type=int, default=256,
                    help="batch size (a small one shows the part of an update that does not grow with it)")
    ap.add_argument("--per-step", action="store_true",
                    help="time what one env step costs: the action at batch 1, the update and the env's step "
                         "(measured once, added); the ratios then estimate bench/sac.py's, in one process")
    args = ap.parse_args(argv)
    if args.threads < 1:
        ap.error("--threads must be >= 1")
    if args.rounds < 1 or args.updates < 1 or args.batch < 1:
        ap.error("--rounds, --updates and --batch must be >= 1")
    torch.set_num_threads(args.threads)
    agents = {}
    for m in args.models:
        if m.partition("+")[2] not in SUFFIXES:
            ap.error(f"unknown case suffix in {m!r} ({', '.join(SUFFIXES[1:])})")
        try:
            agent, obs_dim, action_dim = agent_for(m, args.env)
        except ValueError as e:  # an unknown model or env (rpp.experiments' ValidationError, gymnasium's)
            ap.error(f"{m} on {args.env}: {e}")
        agents[m] = (agent, batch_for(obs_dim, action_dim, args.batch))
    times: dict[str, list[float]] = {m: [] for m in agents}
    env_ms = env_step_ms(args.env) if args.per_step else 0.0

    def step(agent, batch) -> None:
        if args.per_step:
            agent.act(batch["obs"][:1])
        agent.update(batch)

    for m, (agent, batch) in agents.items():  # warm-up (and compilation)
        for _ in range(5):
            step(agent, batch)
    for _ in range(args.rounds):
        for m, (agent, batch) in agents.items():
            t = time.perf_counter()
            for _ in range(args.updates):
                step(agent, batch)
            times[m].append((time.perf_counter() - t) / args.updates * 1e3 + env_ms)
    base = statistics.median(times[args.models[0]])
    what = f"act + update + env step ({env_ms:.2f} ms)" if args.per_step else "updates"
    print(f"{args.env}, batch {args.batch}, {args.threads} thread(s), {args.rounds} x {args.updates} {what} per model")
    print(f"{'model':<20} {'step ms' if args.per_step else 'update ms':>10} {'rounds':>24} {'vs ' + args.models[0]:>10} {'matmul share':>13} {'ops/update':>11}")
    for m, (agent, batch) in agents.items():
        share, ops = profile_share(agent, batch, min(args.updates, 10))
        med = statistics.median(times[m])
        rounds = " ".join(f"{t:.1f}" for t in times[m])
        print(f"{m:<20} {med:>10.1f} {rounds:>24} {base / med:>9.2f}x {share:>12.0%} {ops:>11}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
