"""Where an RPP policy's non-equivariance sits: one mujoco_sac checkpoint taken apart.

Loads the latest checkpoint of an ``rpp_policy`` / ``rpp_policy_critic`` job (its networks and replay
buffer, from the worker's runs directory; the config from the database) and prints, on the last
``--states`` states of its replay buffer:

- the policy's equivariance error (``rpp.rl.networks.policy_equivariance_error``) as trained, with the
  free weights zeroed, the free biases zeroed, the head's free path zeroed, the nonlinearities' free
  gains zeroed, and everything free zeroed (which part of the free path makes it non-equivariant);
- per RPP linear layer, the norms of its equivariant and free weights (the weight-norm share that
  ``actor_free_fraction`` logs) beside the RMS of what each contributes to that layer's output on those
  states (the share that acts): the gradient of a layer's weight is ``g h^T``, so a free weight grows
  along the inputs the layer actually sees, and a small share of the norm can be a large share of the
  output.

A diagnostic, not a pass/fail test. The checkpoint is the one a running job last wrote (every
``checkpoint_every`` steps; a finished job's is removed, so take it while the job runs or copy it).

Examples:
  python bench/rpp_policy_anatomy.py --db sqlite:///results.db --job 1127 --runs-dir runs
  python bench/rpp_policy_anatomy.py --db sqlite:///results.db --job 1127 --checkpoint /tmp/ck1127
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

import sqlalchemy as sa  # noqa: E402

from jobs.db import engine, jobs as jobs_table, read  # noqa: E402
from rpp.experiments import get, read_checkpoint  # noqa: E402
from rpp.experiments.logger import CHECKPOINT_FILE  # noqa: E402
from rpp.experiments.mujoco_sac import build_agent  # noqa: E402
from rpp.nn import RPPGatedNonlinearity, RPPLinear, zeroed  # noqa: E402
from rpp.rl import symmetries  # noqa: E402
from rpp.rl.networks import policy_equivariance_error  # noqa: E402
from rpp.rl.replay import load_transitions  # noqa: E402


def job_config(db: str | None, job: int, models: tuple[str, ...] | None = ("rpp_policy", "rpp_policy_critic"),
               tool: str = "rpp_policy_anatomy") -> dict:
    """The validated config of mujoco_sac job ``job`` (one of ``models``; None: any)."""
    with read(engine(db, readers_ok=True)) as conn:
        row = conn.execute(sa.select(jobs_table.c.experiment, jobs_table.c.config)
                           .where(jobs_table.c.id == job)).first()
    if row is None:
        raise SystemExit(f"{tool}: error: no job {job} in the database")
    if row.experiment != "mujoco_sac" or (models is not None and row.config.get("model") not in models):
        raise SystemExit(f"{tool}: error: job {job} is not a mujoco_sac job"
                         + (f" of {' or '.join(models)}" if models else ""))
    return get("mujoco_sac").validate(row.config)


def find_checkpoint(runs_dir: Path, job: int, tool: str = "rpp_policy_anatomy") -> Path:
    """The checkpoint folder of ``job`` under a worker's ``--runs-dir`` (``RUNS_DIR/DB_ID/JOB_ID/checkpoint``)."""
    hits = sorted(p for p in runs_dir.glob(f"*/{job}/checkpoint") if (p / CHECKPOINT_FILE).exists())
    if not hits:
        raise SystemExit(f"{tool}: error: no checkpoint of job {job} under {runs_dir}/*/{job}/checkpoint")
    return hits[-1]


def load_checkpoint(runs_dir: Path, job: int, checkpoint: Path | None = None,
                    tool: str = "rpp_policy_anatomy") -> tuple[Path, dict]:
    """``(folder, saved state)`` of ``job``'s checkpoint: ``checkpoint`` if given, else found under ``runs_dir``."""
    ck = checkpoint or find_checkpoint(runs_dir, job, tool=tool)
    saved = read_checkpoint(ck)
    if saved is None:
        raise SystemExit(f"{tool}: error: no readable checkpoint in {ck}")
    return ck, saved


def parse_args(ap: argparse.ArgumentParser, count: str, count_help: str, count_default: int) -> argparse.Namespace:
    """Add the options both checkpoint tools share (``--db --runs-dir --threads`` and a positive count), parse,
    and set torch's threads."""
    ap.add_argument("--db", default=None, help="database URL (default: $JOBS_DB, else sqlite:///results.db)")
    ap.add_argument("--runs-dir", type=Path, default=Path("runs"), help="the worker's --runs-dir")
    ap.add_argument(f"--{count}", type=int, default=count_default, help=count_help)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if getattr(args, count) < 1:
        ap.error(f"--{count} must be >= 1")
    torch.set_num_threads(args.threads)
    return args


@torch.no_grad()
def layer_outputs(actor, x: torch.Tensor) -> list[tuple[str, float, float, float, float]]:
    """Per RPP linear layer: (name, |W_eq|, |W_free|, rms of W_eq h, rms of W_free h) on its inputs ``h``
    when the actor acts on ``x``."""
    rows = []
    h = actor.sym.features(x).t()  # features first, as the network computes
    for i, layer in enumerate(actor.net.network):
        lin = layer if isinstance(layer, RPPLinear) else layer.linear
        eq, free = lin.equivariant_weight(), lin.weight_basic
        rows.append((f"network.{i}" + ("" if lin is layer else ".linear"), float(eq.norm()), float(free.norm()),
                     float((eq @ h).pow(2).mean().sqrt()), float((free @ h).pow(2).mean().sqrt())))
        h = layer.forward_t(h)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--job", type=int, required=True, help="the mujoco_sac job id")
    ap.add_argument("--checkpoint", type=Path, default=None, help="a checkpoint directory (instead of --runs-dir)")
    args = parse_args(ap, "states", "the last N replay states to measure on", 5000)
    cfg = job_config(args.db, args.job)
    ck, saved = load_checkpoint(args.runs_dir, args.job, args.checkpoint)
    sym = symmetries.get(cfg["env"], variant=cfg["variant"])
    buf = ck / saved["buffer_file"]
    if not buf.exists():  # a finished job deletes its resume buffer; one that published its buffer kept that
        buf = ck.parent / "replay_buffer.npz"
    if not buf.exists():
        sys.exit(f"rpp_policy_anatomy: error: job {args.job} finished without publishing its replay buffer, "
                 "and its checkpoint's is gone: measure a running job, or run it with publish_buffer: true")
    obs = load_transitions(buf)["obs"]
    agent = build_agent(cfg, sym, obs.shape[1], sym.action_dim, "cpu")
    agent.load_training_state(saved["agent"])
    actor = agent.actor
    states = obs[-args.states:].astype(np.float64)
    print(f"job {args.job}: {cfg['env']} {cfg['model']}, actor_basic_wd {cfg['actor_basic_wd']:g}, checkpoint at "
          f"{saved['loop']['step']} steps, the last {len(states)} states of {buf.name}")

    layers = [m for m in actor.modules() if isinstance(m, RPPLinear)]
    gates = [m for m in actor.modules() if isinstance(m, RPPGatedNonlinearity)]
    weights = [m.weight_basic for m in layers]
    biases = [m.bias_basic for m in layers if m.bias_basic is not None]
    gains = [p for g in gates for n, p in g.named_parameters() if n.endswith("_basic")]
    head = [p for p in (layers[-1].weight_basic, layers[-1].bias_basic) if p is not None]
    print(f"{'policy equivariance error':<44}{policy_equivariance_error(actor, sym, states):>10.4f}")
    for what, ps in (("free weights zeroed", weights), ("free biases zeroed", biases),
                     ("head's free path zeroed", head), ("nonlinearities' free gains zeroed", gains),
                     ("everything free zeroed", weights + biases + gains)):
        with zeroed(ps):
            err = policy_equivariance_error(actor, sym, states)
        print(f"{'  ' + what:<44}{err:>10.4f}")

    print(f"\n{'layer':<22}{'|W_eq|':>10}{'|W_free|':>10}{'norm share':>12}{'rms W_eq h':>12}{'rms W_free h':>14}"
          f"{'output share':>14}")
    x = torch.as_tensor(states, dtype=torch.float32)
    for name, eq, free, oeq, ofree in layer_outputs(actor, x):
        print(f"{name:<22}{eq:>10.3f}{free:>10.4f}{free / (eq + free):>12.4f}{oeq:>12.4f}{ofree:>14.4f}"
              f"{ofree / (oeq + ofree):>14.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
