"""Would stacking seeds pay? One SAC update of k seeds' MLP networks as batched matmuls vs k single updates.

The question of issue #9: does running several seeds of one grid point in one process, their networks
stacked, beat one process per seed and core? The update (batch 256, one per env step) is what a SAC run
spends its time on, so this times it alone, with the same thread count on both sides, interleaved over
``--rounds`` rounds in this process (a load on the machine hits both the same way):

- ``single``: rpp.rl's SAC update (MLP actor, twin MLP critics), as one job runs it;
- ``stacked k``: the same update for k independent seeds at once: every layer a ``(k, in, out)`` batched
  matmul, each seed's losses, temperature and gradient-norm clipping its own (the clipping is per seed,
  as separate runs clip theirs), one fused Adam over the stacked parameters.

Printed: milliseconds per update and ``per-seed speedup = k * t(single) / t(stacked k)``: above 1,
stacking k seeds on these threads beats running them one after another on them, i.e. one process per
core (a 2-core machine runs 2 single jobs at once, each at the ``--threads 1`` rate). The env steps of k
seeds cost the same either way and are not timed. MLP networks only: RPP-EMLP layers have no stacked
form here.

Examples:
  python bench/stacked_sac.py                      # 1 thread, k = 2 and 4, Hopper-v5's sizes
  python bench/stacked_sac.py --threads 2 --k 2 4 8
  python bench/stacked_sac.py --device cuda --k 4 16
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# bench/ holds queue.py, which would shadow the standard library's queue (torch imports it)
sys.path = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import torch  # noqa: E402
from torch import nn  # noqa: E402

from rpp.rl.networks import SMALL_INIT, EnsembleLinear, MLPActor, MLPTwinQ, std_from_raw, tanh_gaussian  # noqa: E402
from rpp.rl.sac import SAC, SACConfig  # noqa: E402


class StackedSAC(nn.Module):
    """k independent MLP SAC agents updated together (the update of :class:`rpp.rl.sac.SAC` per seed)."""

    def __init__(self, k: int, obs_dim: int, action_dim: int, hidden: int = 256, cfg: SACConfig | None = None,
                 device: str = "cpu") -> None:
        super().__init__()
        self.k, self.a, self.cfg = k, action_dim, cfg or SACConfig()
        self.actor = nn.ModuleList([EnsembleLinear(k, obs_dim, hidden), EnsembleLinear(k, hidden, hidden),
                                    EnsembleLinear(k, hidden, 2 * action_dim, gain=math.sqrt(2) * SMALL_INIT)])
        dims = [obs_dim + action_dim, hidden, hidden, 1]
        self.critic = nn.ModuleList(EnsembleLinear(2 * k, a, b) for a, b in zip(dims, dims[1:]))  # (twin, seed)
        self.target = nn.ModuleList(EnsembleLinear(2 * k, a, b) for a, b in zip(dims, dims[1:]))
        self.target.load_state_dict(self.critic.state_dict())
        self.target.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.zeros(k))
        self.to(device)
        adam = {"lr": self.cfg.lr, "betas": self.cfg.betas, "eps": 1e-8, "fused": True}
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), **adam)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), **adam)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], **adam)
        self.target_entropy = -action_dim / 2

    def pi(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = obs
        for i, layer in enumerate(self.actor):
            h = layer(h) if i == len(self.actor) - 1 else torch.relu(layer(h))
        mean, raw = h.split(self.a, dim=-1)
        return mean, std_from_raw(raw)

    def q(self, layers: nn.ModuleList, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``(2, k, B)``: each seed's twin Q values."""
        k, b = obs.shape[:2]
        h = torch.cat([obs, action], -1).repeat(2, 1, 1)
        for i, layer in enumerate(layers):
            h = layer(h)
            if i < len(layers) - 1:
                h = torch.relu(h)
        return h.view(2, k, b)

    def _step(self, opt: torch.optim.Optimizer, loss: torch.Tensor, params: list[torch.Tensor], twin: bool) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        grads = [p.grad for p in params]
        # each seed's global norm, as clip_grad_norm_ computes it for a single run
        sq = [g.pow(2).reshape(g.shape[0], -1).sum(1) for g in grads]
        per_seed = torch.stack([s.view(2, self.k).sum(0) if twin else s for s in sq]).sum(0).sqrt()
        coef = (self.cfg.grad_clip / (per_seed + 1e-6)).clamp(max=1.0)
        coef = coef.repeat(2) if twin else coef
        torch._foreach_mul_(grads, [coef.view(-1, *([1] * (g.dim() - 1))) for g in grads])
        opt.step()

    def update(self, batch: dict[str, torch.Tensor]) -> None:
        cfg = self.cfg
        obs, action, reward, next_obs = batch["obs"], batch["action"], batch["reward"], batch["next_obs"]
        not_done = 1.0 - batch["terminated"]
        alpha = self.log_alpha.detach().exp()[:, None]
        with torch.no_grad():
            mean, std = self.pi(next_obs)
            next_action, next_logp = tanh_gaussian(mean, std)
            next_q = self.q(self.target, next_obs, next_action).min(0).values
            target = reward + cfg.gamma * not_done * (next_q - alpha * next_logp)
        q = self.q(self.critic, obs, action)
        self._step(self.critic_opt, (q - target).pow(2).mean(-1).sum(), list(self.critic.parameters()), True)
        with torch.no_grad():
            torch._foreach_lerp_(list(self.target.parameters()), list(self.critic.parameters()), cfg.tau)
        self.critic.requires_grad_(False)
        mean, std = self.pi(obs)
        new_action, logp = tanh_gaussian(mean, std)
        q_pi = self.q(self.critic, obs, new_action).min(0).values
        self._step(self.actor_opt, (alpha * logp - q_pi).mean(-1).sum(), list(self.actor.parameters()), False)
        self.critic.requires_grad_(True)
        entropy = -logp.detach().mean(-1)
        alpha_loss = (self.log_alpha.exp() * (entropy - self.target_entropy)).sum()
        self._step(self.alpha_opt, alpha_loss, [self.log_alpha], False)


def batch(lead: tuple[int, ...], obs_dim: int, action_dim: int, device: str, gen: torch.Generator) -> dict:
    def r(*shape):
        return torch.randn(*lead, *shape, generator=gen).to(device)

    return {"obs": r(obs_dim), "action": r(action_dim).tanh(), "reward": r(), "next_obs": r(obs_dim),
            "terminated": (r() > 2).float()}


def time_updates(update, batches: list[dict], device: str) -> float:
    """Seconds per update (median over the batches' updates)."""
    times = []
    for b in batches:
        t = time.perf_counter()
        update(b)
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--k", type=int, nargs="+", default=[2, 4], help="seeds stacked (default: 2 4)")
    ap.add_argument("--obs-dim", type=int, default=11, help="default: Hopper-v5's")
    ap.add_argument("--action-dim", type=int, default=3)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--updates", type=int, default=60, help="timed updates per case and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    try:
        torch.device(args.device)
    except RuntimeError:
        ap.error(f"--device {args.device!r}: not a torch device")
    if args.threads < 1:
        ap.error("--threads must be >= 1")
    if any(k < 1 for k in args.k) or args.updates < 1 or args.rounds < 1 or args.threads < 1:
        ap.error("--k, --updates, --rounds and --threads must be >= 1")
    if args.device == "cuda" and not torch.cuda.is_available():
        ap.error("--device cuda: no CUDA device here")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    o, a, dev = args.obs_dim, args.action_dim, args.device
    single = SAC(MLPActor(o, a), MLPTwinQ(o, a), a).to(dev)
    cases = {"single": (single.update, ())}
    for k in args.k:
        cases[f"stacked {k}"] = (StackedSAC(k, o, a, device=dev).update, (k,))
    for update, lead in cases.values():  # warm-up
        for _ in range(10):
            update(batch((*lead, args.batch), o, a, dev, gen))
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.rounds):
        for name, (update, lead) in cases.items():
            bs = [batch((*lead, args.batch), o, a, dev, gen) for _ in range(args.updates)]
            times[name].append(time_updates(update, bs, dev))
    t1 = statistics.median(times["single"])
    print(f"SAC update, MLP (256, 256), batch {args.batch}, obs {o}, action {a}, {dev}, "
          f"{args.threads} thread(s); median of {args.rounds} rounds x {args.updates} updates")
    print(f"{'case':<12}{'ms/update':>11}{'ms/seed':>10}{'per-seed speedup':>18}")
    print(f"{'single':<12}{t1 * 1e3:>11.2f}{t1 * 1e3:>10.2f}{1.0:>18.2f}")
    for k in args.k:
        t = statistics.median(times[f"stacked {k}"])
        print(f"{f'stacked {k}':<12}{t * 1e3:>11.2f}{t / k * 1e3:>10.2f}{k * t1 / t:>18.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
