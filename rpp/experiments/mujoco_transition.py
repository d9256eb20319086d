"""MuJoCo transition models (RPP paper C.4): MLP vs RPP-EMLP dynamics models on a SAC replay buffer.

One job = one (env, model, variant, seed). The data is the replay buffer the finished baseline SAC job
of the same env and seed published (artefact ``replay_buffer``, through the grid's ``needs:``): its
transitions are cut into trajectories at episode ends, ``n_heldout`` whole episodes of at least
``heldout_len`` transitions are held out (their first ``heldout_len`` steps are the long-horizon test),
and ``n_chunks`` windows of ``chunk_len`` transitions are drawn uniformly, without replacement, from
the other episodes (so no chunk crosses an episode end or touches a held-out episode).

States are the features the SAC networks see (``rpp.rl.symmetries``: ``sym.features``), actions in the
rep's layout. A model predicts ``x_{t+1} = x_t + NN(x_t, u_t)``: ``mlp`` is 2 hidden layers of 256
with swish, ``rpp`` an RPP-EMLP from ``state_rep + action_rep`` to ``state_rep`` with the env's
``middle_rep`` as hidden layers and the paper's priors (1e6 equivariant, 3 free). The loss is the mean
absolute error of the ``chunk_len``-step rollout from each chunk's first state under its actions (plus
``prior_penalty() / n_chunks``). Evaluations log the held-out rollout error (mean absolute error over
the features, averaged over the held-out trajectories) at each horizon in ``horizons`` and each RPP
layer's free fraction. A rollout that diverges (its error non-finite or above ``DIVERGED`` = 1e6 in
feature units) counts with error 1e6 rather than NaN, and ``rollout_diverged_h{H}`` logs the fraction of
held-out trajectories that did so by horizon H; ``rollout_median_h{H}`` is the median over the held-out
trajectories, which such an outlier does not move. A model whose bilinear layers make it grow faster than
linearly can blow up inside a training rollout (an RPP on Swimmer reached states of 1e22 within 10
steps at epoch 36 and its loss became NaN); ``clip_states: c`` clamps the training rollouts' states to
``c`` times the largest |feature| seen in training (a no-op for a model that stays in range).

The released code has no such model (docs/original-code/transition-cifar-uci.md: its
experiments/mujoco_models.py trains GRU / NODE / HNN pathway sums on smoothed, unstandardised chunks
of 20); this follows the appendix. ``scale``: ``none`` (the original left states unstandardised) or
``global`` (states divided by one standard deviation over all features: a per-feature scale would not
commute with the reps and would break the symmetry).
"""
from __future__ import annotations

import time

import numpy as np

from .experiment import Experiment, Param
from .params import optimizer_param, training_params

ENVS = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Swimmer-v5", "Ant-v5", "Humanoid-v5")


def trajectories(arrays: dict[str, np.ndarray]) -> list[tuple[int, int]]:
    """``(start, stop)`` transition ranges of the buffer's episodes (oldest first; an unfinished last
    episode counts too). Within one, ``next_obs[t] == obs[t + 1]``."""
    ends = np.flatnonzero(arrays["episode_end"] > 0.5)
    out, start = [], 0
    for e in ends:
        out.append((start, int(e) + 1))
        start = int(e) + 1
    if start < len(arrays["episode_end"]):
        out.append((start, len(arrays["episode_end"])))
    return out


def split(arrays: dict[str, np.ndarray], n_chunks: int, chunk_len: int, n_heldout: int, heldout_len: int,
          seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Start indices of the training chunks ``(n_chunks,)`` and of the held-out trajectories
    ``(n_heldout,)``, as described in the module docstring; ValueError when the buffer is too small."""
    rng = np.random.default_rng(seed)
    eps = trajectories(arrays)
    long = [i for i, (a, b) in enumerate(eps) if b - a >= heldout_len]
    if len(long) < n_heldout:
        raise ValueError(f"the buffer has {len(long)} episodes of at least {heldout_len} transitions; "
                         f"n_heldout={n_heldout} needs that many")
    held = set(rng.choice(long, size=n_heldout, replace=False).tolist()) if n_heldout else set()
    starts = [np.arange(a, b - chunk_len + 1) for i, (a, b) in enumerate(eps) if i not in held and b - a >= chunk_len]
    pool = np.concatenate(starts) if starts else np.zeros(0, dtype=np.int64)
    if len(pool) < n_chunks:
        raise ValueError(f"the buffer has {len(pool)} windows of {chunk_len} transitions outside the held-out "
                         f"episodes; n_chunks={n_chunks} needs that many")
    chunks = np.sort(rng.choice(pool, size=n_chunks, replace=False))
    return chunks, np.array(sorted(eps[i][0] for i in held), dtype=np.int64)


def windows(x: np.ndarray, x_next: np.ndarray, u: np.ndarray, starts: np.ndarray, length: int):
    """States ``(n, length + 1, d)`` and actions ``(n, length, k)`` of the windows starting at ``starts``."""
    idx = starts[:, None] + np.arange(length)[None, :]
    states = np.concatenate([x[idx[:, :1]], x_next[idx]], axis=1)
    return states, u[idx]


class DeltaModel:
    """``x_{t+1} = x_t + net([x_t, u_t])``, rolled out under a sequence of actions."""

    def __init__(self, net) -> None:
        self.net = net

    def rollout(self, x0, us, bound: float | None = None):
        """States ``(batch, T + 1, d)`` from ``x0 (batch, d)`` under actions ``us (batch, T, k)``; with
        ``bound``, each predicted state clamped to [-bound, bound] (the same box for every feature, so it
        commutes with the signed-permutation reps)."""
        import torch

        xs = [x0]
        for t in range(us.shape[1]):
            x = xs[-1] + self.net(torch.cat([xs[-1], us[:, t]], -1))
            xs.append(x if bound is None else x.clamp(-bound, bound))
        return torch.stack(xs, 1)


DIVERGED = 1e6
"""The error a diverged held-out rollout counts with (feature units)."""


def rollout_metrics(pred, target, horizons, scale: float = 1.0) -> dict[str, float]:
    """``rollout_err_h{H}`` (mean over trajectories of the mean absolute feature error at step H, a
    diverged trajectory counting :data:`DIVERGED`), ``rollout_median_h{H}`` (the median over trajectories:
    one diverged trajectory of 50 does not move it) and ``rollout_diverged_h{H}`` (the diverged fraction)
    from predicted and true states ``(trajectories, T + 1, d)``."""
    err = (pred - target).abs().mean(-1) * scale  # (trajectory, step)
    diverged = ~(err <= DIVERGED)  # NaN and inf included
    err = err.masked_fill(diverged, DIVERGED)
    mean, median = err.mean(0), err.double().quantile(0.5, dim=0)
    out = {f"rollout_err_h{h}": float(mean[h]) for h in horizons}
    out.update({f"rollout_median_h{h}": float(median[h]) for h in horizons})
    out.update({f"rollout_diverged_h{h}": float(diverged[:, h].float().mean()) for h in horizons})
    return out


def build_net(cfg: dict, sym, device):
    from rpp.nn import MLP, RPPEMLP

    if cfg["model"] == "mlp":
        return MLP(sym.state_dim + sym.action_dim, sym.state_dim, ch=cfg["ch"], num_layers=cfg["num_layers"]).to(device)
    return RPPEMLP(sym.state_rep + sym.action_rep, sym.state_rep, sym.group, ch=sym.middle_rep,
                   num_layers=cfg["num_layers"], equiv_prior_var=cfg["equiv_prior_var"],
                   basic_prior_var=cfg["basic_prior_var"]).to(device)


def run(cfg: dict, log) -> dict:
    import torch

    from rpp.nn import free_fractions
    from rpp.rl import symmetries
    from rpp.rl.replay import load_transitions

    from .training import make_optimizer, train_map

    torch.manual_seed(cfg["seed"])
    device = torch.device(log.device)
    sym = symmetries.get(cfg["env"], cfg["variant"])
    arrays = load_transitions(cfg["replay_buffer"])
    x, x_next = sym.features(arrays["obs"]), sym.features(arrays["next_obs"])
    u = sym.actions_from_env(arrays["action"])
    chunks, held = split(arrays, cfg["n_chunks"], cfg["chunk_len"], cfg["n_heldout"], cfg["heldout_len"],
                         1000 + cfg["seed"])
    tr_x, tr_u = windows(x, x_next, u, chunks, cfg["chunk_len"])
    te_x, te_u = windows(x, x_next, u, held, cfg["heldout_len"])
    scale = float(tr_x.std()) if cfg["scale"] == "global" else 1.0
    as_t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32, device=device)  # noqa: E731
    tr_x, tr_u, te_x, te_u = as_t(tr_x / scale), as_t(tr_u), as_t(te_x / scale), as_t(te_u)

    net = build_net(cfg, sym, device)
    model = DeltaModel(net)
    opt = make_optimizer(net.parameters(), cfg, net)
    horizons = [h for h in cfg["horizons"] if h <= cfg["heldout_len"]]

    bound = cfg["clip_states"] * float(tr_x.abs().max()) if cfg["clip_states"] else None

    def batch_loss(idx):
        pred = model.rollout(tr_x[idx, 0], tr_u[idx], bound)
        return (pred[:, 1:] - tr_x[idx, 1:]).abs().mean()

    def rollout_errors() -> dict[str, float]:
        with torch.no_grad():
            pred = model.rollout(te_x[:, 0], te_u[:, :max(horizons)])
        return rollout_metrics(pred, te_x[:, :max(horizons) + 1], horizons, scale)

    def evaluate() -> dict[str, float]:
        res = rollout_errors()
        res.update({f"free_fraction_L{i}": v for i, v in enumerate(free_fractions(net).values())})
        return res

    t0 = time.perf_counter()
    if not train_map(net, opt, len(tr_x), cfg, log, batch_loss, evaluate, train_key="train_l1"):
        return {}
    train_s = time.perf_counter() - t0
    out = rollout_errors()
    out.update({"train_s": train_s, "epoch_s": train_s / cfg["epochs"], "scale": scale,
                "params": sum(p.numel() for p in net.parameters()), "transitions": int(len(arrays["obs"]))})
    return out


EXPERIMENT = Experiment(
    name="mujoco_transition",
    doc="MuJoCo transition models on a SAC replay buffer: MLP vs RPP-EMLP, rollout error vs horizon",
    run=run,
    params={
        "env": Param("str", "Hopper-v5", "gymnasium env id (the buffer's)", choices=ENVS),
        "model": Param("str", "rpp", "mlp (2 x 256, swish) or rpp (RPP-EMLP on the env's reps)", choices=("mlp", "rpp")),
        "variant": Param("str", "verified", "symmetry reps of the RPP model: verified or paper",
                         choices=("verified", "paper")),
        "replay_buffer": Param("path", Param.REQUIRED, "the SAC job's replay buffer (.npz; from needs:)"),
        "n_chunks": Param("int", 5000, "training chunks", min=1),
        "chunk_len": Param("int", 10, "transitions per training chunk (the rollout length of the loss)", min=1),
        "n_heldout": Param("int", 50, "held-out trajectories (whole episodes, disjoint from training)", min=1),
        "heldout_len": Param("int", 100, "steps of each held-out trajectory", min=1),
        "horizons": Param("list", [1, 10, 25, 50, 100], "held-out rollout horizons logged"),
        "scale": Param("str", "none", "none (the original) or global (one std over all state features)",
                       choices=("none", "global")),
        "clip_states": Param("float", 0.0, "training rollouts clamp predicted states to this many times the "
                             "largest |feature| of the training states (0: no clamp)", min=0.0, since="0.3"),
        "ch": Param("int", 256, "MLP hidden width (the RPP model uses the env's middle_rep)", min=1),
        "num_layers": Param("int", 2, "hidden layers", min=1),
        "equiv_prior_var": Param("float", 1e6, "RPP: prior variance of the equivariant path", min=0),
        "basic_prior_var": Param("float", 3.0, "RPP: prior variance of the free path", min=0),
        **training_params(epochs=500, eval_every=25, checkpoint_every=25, batch_size=500, lr=1e-3),
        **optimizer_param(),
    },
)
