"""SAC speed: env steps/s with one gradient step per env step (batch 256), ours vs stable-baselines3.

Each case runs in a fresh process, cases interleaved over ``--repeats`` rounds; a rate is the steps
between two late progress marks over the time between them (start-up, the random-action phase and
evaluation cancel out); a ratio is the median over rounds of the ratio within each round, whose runs
are minutes apart (a shared machine drifts more than that between rounds). stable-baselines3 runs
from its own environment (``--sb3-python``, or $SB3_PYTHON; see bench/sb3-requirements.txt) with the
same env, batch, network and threads. Also times the actor at batch 1 (what every env step pays),
MLP vs RPP, in this process.

Examples:
  python bench/sac.py                                       # Hopper-v5, 2 threads, every case
  SB3_PYTHON=/opt/sb3/bin/python python bench/sac.py --repeats 3
  python bench/sac.py --env Walker2d-v5 --cases mlp rpp_policy --steps 1500
  python bench/sac.py --threads 1 --cases mlp rpp_policy_critic rpp_policy_critic+compile
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ holds queue.py, which would shadow the standard library's queue (torch imports it)
sys.path = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

OURS = textwrap.dedent("""
    import json, sys, time, torch
    torch.set_num_threads({threads})
    from rpp.experiments import get, Logger
    marks = []
    class L(Logger):
        def _record(self, step, scalars):
            if "critic_loss" in scalars:
                marks.append((step + 1, time.perf_counter()))
    exp = get("mujoco_sac")
    cfg = exp.validate(dict(env="{env}", model="{model}", total_steps={total}, start_steps={start},
                            log_every={every}, eval_every=10**9, eval_episodes=1, checkpoint_every=0,
                            publish_buffer=False, seed=0, compile={compile}))
    import tempfile
    exp.run(cfg, L(tempfile.mkdtemp()))
    print(json.dumps(marks))
""")

SB3 = textwrap.dedent("""
    import json, time, torch, gymnasium as gym
    torch.set_num_threads({threads})
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    marks = []
    class C(BaseCallback):
        def _on_step(self):
            n = self.num_timesteps
            if n > {start} and (n - {start}) % {every} == 0:
                marks.append((n, time.perf_counter()))
            return True
    env = gym.make("{env}")
    model = SAC("MlpPolicy", env, learning_starts={start}, batch_size=256, train_freq=1, gradient_steps=1,
                policy_kwargs=dict(net_arch=[256, 256]), seed=0, verbose=0, device="cpu")
    model.learn({total}, callback=C())
    print(json.dumps(marks))
""")


def rate(marks: list[list[float]]) -> float:
    """Steps per second between the second mark and the last (the first window still warms up)."""
    (n0, t0), (n1, t1) = marks[1], marks[-1]
    return (n1 - n0) / (t1 - t0)


def run_case(case: str, args) -> float:
    start, every = args.start, args.steps // 4
    total = start + args.steps
    model, _, how = case.partition("+")  # e.g. rpp_policy_critic+compile: torch.compile's RPP networks
    fmt = dict(threads=args.threads, env=args.env, model=model, total=total, start=start, every=every,
               compile=how == "compile")
    if case == "sb3":
        cmd = [args.sb3_python, "-c", SB3.format(**fmt)]
    else:
        cmd = [sys.executable, "-c", OURS.format(**fmt)]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": str(args.threads)}
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    if out.returncode != 0:
        raise SystemExit(f"bench/sac.py: case {case} failed:\n{out.stderr[-2000:]}")
    return rate(json.loads(out.stdout.strip().splitlines()[-1]))


def actor_batch1(env_id: str, threads: int, calls: int = 3000) -> dict[str, float]:
    """Median microseconds of one ``agent.act`` at batch 1, MLP actor vs RPP actor: the first call after
    an update (the weights changed, as at every training step) and calls within ``frozen_weights()``."""
    import torch

    from rpp.experiments import get
    from rpp.experiments.mujoco_sac import build_agent
    from rpp.rl import symmetries

    torch.set_num_threads(threads)
    sym = symmetries.get(env_id)
    import gymnasium as gym

    env = gym.make(env_id, **sym.env_kwargs)
    obs = torch.as_tensor(env.reset(seed=0)[0], dtype=torch.float32)[None]
    from rpp.nn import frozen_weights

    out = {}
    for model in ("mlp", "rpp_policy"):
        cfg = get("mujoco_sac").validate({"env": env_id, "model": model})
        agent = build_agent(cfg, sym, obs.shape[1], env.action_space.shape[0], "cpu")
        params = list(agent.actor.parameters())
        for frozen in (False, True):
            with frozen_weights() if frozen else contextlib.nullcontext():
                times = []
                for i in range(200 + calls):
                    if not frozen:  # as after an update: every actor weight changed (version bumped)
                        with torch.no_grad():
                            torch._foreach_add_(params, 0.0)
                    t = time.perf_counter()
                    agent.act(obs)
                    if i >= 200:
                        times.append(time.perf_counter() - t)
            out[model + (" frozen" if frozen else "")] = statistics.median(times) * 1e6
    return out


def main() -> int:
    from rpp.rl.symmetries import ENVS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="Hopper-v5", choices=ENVS)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2000, help="timed steps after the random phase")
    ap.add_argument("--start", type=int, default=300, help="random steps before learning")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--cases", nargs="*", default=["mlp", "rpp_policy", "rpp_policy_critic", "sb3"],
                    help="mlp, rpp_policy, rpp_policy_critic (each also as NAME+compile: compile: true), sb3")
    ap.add_argument("--sb3-python", default=os.environ.get("SB3_PYTHON"))
    ap.add_argument("--actor-only", action="store_true", help="only the batch-1 actor timings")
    args = ap.parse_args()
    if args.threads < 1:
        ap.error("--threads must be >= 1")
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    if args.actor_only:
        _print_actor(actor_batch1(args.env, args.threads))
        return 0
    cases = [c for c in args.cases if c != "sb3" or args.sb3_python]
    if "sb3" in args.cases and not args.sb3_python:
        print("stable-baselines3 not measured: pass --sb3-python or set SB3_PYTHON", file=sys.stderr)
    rates: dict[str, list[float]] = {c: [] for c in cases}
    for r in range(args.repeats):
        for c in cases:
            rates[c].append(run_case(c, args))
            print(f"round {r + 1}: {c:18s} {rates[c][-1]:7.1f} env steps/s", file=sys.stderr, flush=True)
    med = {c: statistics.median(v) for c, v in rates.items()}
    print(f"\n{args.env}, {args.threads} threads, batch 256, 1 update per step, median of {args.repeats} round(s);")
    print("ratios: the median over rounds of each round's ratio (the runs of one round are minutes apart, so")
    print("the machine's drift between rounds cancels), with their range")
    print("| case | env steps/s | / our mlp | / sb3 |")
    print("|---|---|---|---|")
    for c in cases:
        print(f"| {c} | {med[c]:.1f} | {_ratio(rates, c, 'mlp')} | {_ratio(rates, c, 'sb3')} |")
    _print_actor(actor_batch1(args.env, args.threads))
    return 0


def _ratio(rates: dict[str, list[float]], case: str, base: str) -> str:
    """``case / base`` per round: median (min-max), or "-" when ``base`` was not run."""
    if base not in rates:
        return "-"
    per_round = [a / b for a, b in zip(rates[case], rates[base])]
    med = statistics.median(per_round)
    return f"{med:.2f}" if len(per_round) == 1 else f"{med:.2f} ({min(per_round):.2f}-{max(per_round):.2f})"


def _print_actor(a: dict[str, float]) -> None:
    print(f"\nactor at batch 1 (median us): first call after an update mlp {a['mlp']:.0f}, rpp {a['rpp_policy']:.0f} "
          f"(rpp / mlp {a['rpp_policy'] / a['mlp']:.2f}); within frozen_weights (evaluation) mlp "
          f"{a['mlp frozen']:.0f}, rpp {a['rpp_policy frozen']:.0f} "
          f"(rpp / mlp {a['rpp_policy frozen'] / a['mlp frozen']:.2f})")


if __name__ == "__main__":
    sys.exit(main())
