"""How equivariant SAC's policies are over their first updates (the RPP policy against the MLP).

Collects ``--random-steps`` transitions with uniform random actions (what SAC's replay holds when its
updates start), then builds each case's agent as ``mujoco_sac`` does (seed 0) and runs ``--updates``
SAC updates on minibatches of 256 from those transitions, printing after the given numbers of updates the
policy's equivariance error (``rpp.rl.networks.policy_equivariance_error``: the relative error of the
mean action under the env's check elements, on the first 2,000 collected states; 0 = equivariant) and,
for the RPP actor, the free path's share of its weight norm (``free_fraction``). The question: how long
does the RPP policy's small free path keep it near equivariant under the paper's SAC settings? Not a
pass/fail test.

Cases: ``mlp``, ``rpp_policy`` and RPP variants ``rpp_policy+dense`` (``equiv_adam: dense``),
``rpp_policy+orig_init`` (``rpp_init: original``), ``rpp_policy+betas`` (Adam betas (0.9, 0.999)),
``rpp_policy+full_head`` (``small_init: false``: the output layer not started 100x smaller).

``--set KEY=VALUE`` (repeatable) overrides a ``mujoco_sac`` parameter in every case, e.g.
``--set actor_basic_wd=0.01`` for a free-path prior that is not negligible.

``--zero-check``: after the first update of ``rpp_policy``, the error with only the head's free path
zeroed and with every other free path zeroed (which free path makes the policy non-equivariant).

Examples:
  python bench/sac_first_updates.py
  python bench/sac_first_updates.py --env Walker2d-v5 --updates 1 2 5 20 200
  python bench/sac_first_updates.py --cases rpp_policy --updates 1 --zero-check
  python bench/sac_first_updates.py --cases rpp_policy --set actor_basic_wd=0.1 --updates 1 20 200 2000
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

from rpp.experiments import get, yamlconf  # noqa: E402
from rpp.experiments.mujoco_sac import ENVS, build_agent  # noqa: E402
from rpp.rl import symmetries  # noqa: E402
from rpp.rl.envs import make  # noqa: E402
from rpp.nn import RPPGatedNonlinearity, RPPLinear, zeroed  # noqa: E402
from rpp.rl.networks import free_fraction, policy_equivariance_error  # noqa: E402

CASES = {"mlp": ("mlp", {}), "rpp_policy": ("rpp_policy", {}),
         "rpp_policy+dense": ("rpp_policy", {"equiv_adam": "dense"}),
         "rpp_policy+orig_init": ("rpp_policy", {"rpp_init": "original"}),
         "rpp_policy+betas": ("rpp_policy", {"adam_betas": "default"}),
         "rpp_policy+full_head": ("rpp_policy", {"small_init": False})}


def random_transitions(env_id: str, sym, n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """``n`` transitions of uniform random actions (actions scaled to [-1, 1], as SAC stores them)."""
    env = make(env_id, **sym.env_kwargs)
    env.action_space.seed(seed)
    cols = {k: [] for k in ("obs", "action", "reward", "next_obs", "terminated")}
    obs, _ = env.reset(seed=seed)
    high = env.action_space.high
    for _ in range(n):
        a = env.action_space.sample()
        nxt, r, term, trunc, _ = env.step(a)
        for k, v in zip(cols, (obs, a / high, r, nxt, float(term))):
            cols[k].append(v)
        obs = nxt if not (term or trunc) else env.reset()[0]
    out = {k: torch.as_tensor(np.asarray(v), dtype=torch.float32) for k, v in cols.items()}
    out["episode_end"] = torch.zeros(n)
    return out


@torch.no_grad()
def zero_check(actor, sym, states) -> tuple[float, float]:
    """The policy's equivariance error with the head's free path zeroed, then with every other one zeroed
    (the actor is restored after each)."""
    layers = [m for m in actor.modules() if isinstance(m, RPPLinear)]
    gates = [m for m in actor.modules() if isinstance(m, RPPGatedNonlinearity)]

    def free(ms):
        return [p for m in ms for p in (getattr(m, "weight_basic", None), getattr(m, "bias_basic", None))
                if p is not None]

    out = []
    for ps in (free(layers[-1:]), free(layers[:-1] + gates)):
        with zeroed(ps):
            out.append(policy_equivariance_error(actor, sym, states))
    return out[0], out[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="Hopper-v5", choices=ENVS)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--updates", nargs="+", type=int, default=[1, 2, 5, 20, 200], help="print after these")
    ap.add_argument("--random-steps", type=int, default=3000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--zero-check", action="store_true", help="which free path breaks rpp_policy's equivariance")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a mujoco_sac parameter for every case (repeatable), e.g. actor_basic_wd=0.01")
    args = ap.parse_args()
    if min(args.updates) < 1 or args.random_steps < 2000:
        ap.error("--updates must be >= 1 and --random-steps >= 2000")
    overrides = {}
    for item in args.set:
        key, eq, value = item.partition("=")
        if not eq or not key:
            ap.error(f"--set takes KEY=VALUE, not {item!r}")
        overrides[key] = yamlconf.load(value)
    try:
        cfgs = {case: get("mujoco_sac").validate({"env": args.env, "model": CASES[case][0], **CASES[case][1],
                                                  **overrides})
                for case in args.cases}
    except ValueError as e:
        ap.error(str(e))
    torch.set_num_threads(args.threads)
    sym = symmetries.get(args.env)
    data = random_transitions(args.env, sym, args.random_steps)
    states = data["obs"][:2000].numpy()
    print(f"{args.env}: policy equivariance error (free share) after n updates on {args.random_steps} random "
          f"transitions, batch 256, seed 0" + "".join(f", {k}={v}" for k, v in overrides.items()))
    print(f"{'case':<22}" + "".join(f"{f'n={n}':>16}" for n in [0, *args.updates]))
    for case in args.cases:
        model, cfg = CASES[case][0], cfgs[case]
        torch.manual_seed(0)
        agent = build_agent(cfg, sym, data["obs"].shape[1], sym.action_dim, "cpu")
        gen = torch.Generator().manual_seed(0)

        def cell() -> str:
            err = policy_equivariance_error(agent.actor, sym, states)
            return f"{err:.3f}" + (f" ({free_fraction(agent.actor):.3f})" if model != "mlp" else "")

        cells = [cell()]
        for k in range(1, max(args.updates) + 1):
            idx = torch.randint(0, args.random_steps, (256,), generator=gen)
            agent.update({key: v[idx] for key, v in data.items()})
            if k in args.updates:
                cells.append(cell())
            if k == 1 and args.zero_check and case == "rpp_policy":
                head, rest = zero_check(agent.actor, sym, states)
                zeroed = f"after 1 update, head's free path zeroed: {head:.3f}; every other free path zeroed: {rest:.3f}"
        print(f"{case:<22}" + "".join(f"{c:>16}" for c in cells), flush=True)
    if args.zero_check and "rpp_policy" in args.cases:
        print(zeroed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
