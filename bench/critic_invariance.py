"""How invariant SAC's critics are: Q's invariance error from mujoco_sac checkpoints, plain and centred.

For each job, loads its latest checkpoint (networks from the worker's runs directory, config from the
database), plays ``--episodes`` deterministic episodes in the eval env and prints, on their states at the
policy's deterministic actions, the critics' relative invariance error
(``rpp.rl.networks.critic_invariance_error``) as ``eval_critic_equiv_err`` logs it (against Q's rms, which
Q's common offset over the states dominates) and centred (against Q's spread over those states), with
the policy's equivariance error and the critics' free share beside them. A diagnostic, not a test; a
finished job keeps its last checkpoint (``checkpoint_every`` steps before its end) but not its buffer.

Examples:
  python bench/critic_invariance.py --db sqlite:///results.db --runs-dir runs --jobs 1141 1143
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ holds queue.py, which would shadow the standard library's queue (torch imports it)
sys.path = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
import torch  # noqa: E402

from bench.rpp_policy_anatomy import job_config, load_checkpoint, parse_args  # noqa: E402
from rpp.experiments.mujoco_sac import build_agent, evaluate  # noqa: E402
from rpp.nn import frozen_weights  # noqa: E402
from rpp.rl import symmetries  # noqa: E402
from rpp.rl.envs import make  # noqa: E402
from rpp.rl.networks import critic_invariance_error, free_fraction, policy_equivariance_error  # noqa: E402

TOOL = "critic_invariance"


def measure(cfg: dict, saved: dict, episodes: int) -> dict:
    sym = symmetries.get(cfg["env"], variant=cfg["variant"])
    env = make(cfg["env"], **(sym.original_kwargs if cfg["mlp_inputs"] == "original" else sym.env_kwargs))
    obs_dim = env.observation_space.shape[0]
    agent = build_agent(cfg, sym, obs_dim, sym.action_dim, "cpu")
    agent.load_training_state(saved["agent"])
    visited: list = []
    with frozen_weights():
        returns, _ = evaluate(agent, env, episodes, cfg["seed"] + 20_000, "cpu", visited)
        states = np.stack(visited)
        actions = agent.act(torch.as_tensor(states, dtype=torch.float32), deterministic=True).numpy()
        return {"return": float(np.mean(returns)), "states": len(states),
                "policy": policy_equivariance_error(agent.actor, sym, states),
                "critic": critic_invariance_error(agent.critic, sym, states, actions),
                "centred": critic_invariance_error(agent.critic, sym, states, actions, centered=True),
                "free": free_fraction(agent.critic)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, nargs="+", required=True, help="mujoco_sac job ids")
    args = parse_args(ap, "episodes", "deterministic episodes to measure on", 3)
    print(f"{'job':>6}  {'env':<12} {'model':<20} {'step':>7} {'return':>8} {'states':>7} {'policy err':>11} "
          f"{'Q err':>8} {'Q err, centred':>15} {'critic free':>12}")
    for job in args.jobs:
        cfg = job_config(args.db, job, models=None, tool=TOOL)
        _, saved = load_checkpoint(args.runs_dir, job, tool=TOOL)
        r = measure(cfg, saved, args.episodes)
        print(f"{job:>6}  {cfg['env']:<12} {cfg['model']:<20} {saved['loop']['step']:>7} {r['return']:>8.1f} "
              f"{r['states']:>7} {r['policy']:>11.4f} {r['critic']:>8.4f} {r['centred']:>15.4f} {r['free']:>12.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
