"""SAC on gymnasium v5 MuJoCo envs with MLP or RPP-EMLP policies and critics (RPP paper C.3, Table 4, Fig. 6).

One job = one (env, model, seed). Models: ``mlp`` (the baseline), ``rpp_policy`` (RPP actor, MLP critics),
``rpp_policy_critic`` (both RPP), and two ablations not in the paper that say what exact equivariance does:
``emlp_policy`` (the RPP policy without its free path, an exactly equivariant EMLP actor with MLP critics)
and ``emlp_policy_critic`` (RPP policy + critic without free paths: an EMLP actor and invariant EMLP
critics). The loop follows the original RL/train_rpp.py: 9,999 uniform random
actions, then one gradient step per env step from step 10,000 on; evaluation every ``eval_every`` steps
over ``eval_episodes`` deterministic episodes (``tanh(mean)``). Where this differs from the original:
- gymnasium v5 envs (the original ran gym v2 on mujoco-py); the bootstrap is masked on ``terminated``
  only (the original masked on ``done and not 'TimeLimit.truncated' in info``, the same thing in effect);
- each evaluation seeds its env (``seed + 10_000 + k`` for the k-th), so that a resumed run evaluates
  on the same episodes as an uninterrupted one (the original seeded the eval env once);
- ``mlp_inputs: state`` (the default) gives the MLPs the observation the RPP networks see; the original's
  MLPs saw the raw observation, which on Humanoid also holds cinert, cvel and qfrc_actuator
  (``mlp_inputs: original``, as the paper grid sets; the other envs are the same either way);
- the Adam betas default to (0.5, 0.999) for the RPP variants (the appendix; the code's ``--gan_betas``
  flag, off by default there) and (0.9, 0.999) for the MLP baseline;
- the RPP networks' linear layers start as :class:`rpp.nn.RPPLinear` does (``rpp_init: ours``); ``rpp_init:
  original`` starts them as the original's flax layers (:func:`rpp.rl.networks.original_init_`).
``compile: true`` runs the RPP networks' updates through ``torch.compile`` (the original's were jax-jitted).

Each evaluation logs the mean return and length, ``eval_equiv_err``, how far the policy's mean action
is from equivariant on the evaluation states (:func:`rpp.rl.networks.policy_equivariance_error`; the
original logged it every eighth evaluation), and ``eval_critic_equiv_err``, how far the critics' Q is from
invariant there at the policy's deterministic actions (:func:`rpp.rl.networks.critic_invariance_error`;
not in the original); training rows add the free paths' weight-norm shares.

Checkpoints (every ``checkpoint_every`` steps): networks, targets, optimisers, temperature, the replay
buffer (one float32 ``.npz``), both envs' simulator states and random streams, and the loop's
counters, so that a resumed run continues exactly where the checkpoint was taken.
"""
from __future__ import annotations

import math
import time

from .experiment import Experiment, Param

MODELS = ("mlp", "rpp_policy", "rpp_policy_critic", "emlp_policy", "emlp_policy_critic")
FREE_PATH_MODELS = ("rpp_policy", "rpp_policy_critic")  # those whose actor has a free path
EQUIVARIANT_CRITIC_MODELS = ("rpp_policy_critic", "emlp_policy_critic")  # RPP or EMLP critics, not MLPs
ENVS = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Swimmer-v5", "Ant-v5", "Humanoid-v5")


def build_agent(cfg: dict, sym, obs_dim: int, action_dim: int, device):
    """The SAC agent of ``cfg["model"]`` (networks on ``device``)."""
    import torch

    from rpp.nn import prior_var_from_wd
    from rpp.rl.networks import MLPActor, MLPTwinQ, RPPActor, RPPTwinQ
    from rpp.rl.sac import SAC, SACConfig

    def var(wd):  # the original adds wd * |w|^2 to the loss unscaled: n_train = 1
        return prior_var_from_wd(wd, 1) if wd > 0 else None

    hidden = tuple(cfg["hidden"])
    rpp = cfg["model"] != "mlp"
    rank = cfg["bilinear_rank"] or None  # 0: emlp's full family
    free = cfg["model"] in FREE_PATH_MODELS  # RPP networks have free paths; EMLP ones do not
    if rpp:
        actor = RPPActor(sym, var(cfg["actor_equiv_wd"]), var(cfg["actor_basic_wd"]) if free else None,
                         num_layers=len(hidden), small_init=cfg["small_init"], bilinear_rank=rank,
                         init=cfg["rpp_init"], free_path=free)
    else:
        actor = MLPActor(obs_dim, action_dim, hidden, small_init=cfg["small_init"])
    if cfg["model"] in EQUIVARIANT_CRITIC_MODELS:
        critic = RPPTwinQ(sym, var(cfg["critic_equiv_wd"]), var(cfg["critic_basic_wd"]) if free else None,
                          num_layers=len(hidden), bilinear_rank=rank, init=cfg["rpp_init"], free_path=free)
    else:
        critic = MLPTwinQ(obs_dim, action_dim, hidden)
    betas = {"auto": (0.5, 0.999) if rpp else (0.9, 0.999), "gan": (0.5, 0.999), "default": (0.9, 0.999)}
    sac_cfg = SACConfig(gamma=cfg["gamma"], tau=cfg["tau"], lr=cfg["lr"], betas=betas[cfg["adam_betas"]],
                        grad_clip=cfg["grad_clip"] or None, init_temperature=cfg["init_temperature"],
                        target_entropy=cfg["target_entropy"], equiv_adam=cfg["equiv_adam"])
    gen = torch.Generator(device=device).manual_seed(cfg["seed"])
    agent = SAC(actor.to(device), critic.to(device), action_dim, sac_cfg, generator=gen)
    if cfg["compile"]:
        compile_rpp_networks(agent)
    return agent


def compile_rpp_networks(agent) -> int:
    """``torch.compile`` every (RPP-)EMLP of ``agent`` in place (actor, critics, target critics: state dict
    keys unchanged); returns how many. Acting stays eager (:func:`acting`): batch-1 calls would only add
    graphs to compile."""
    from rpp.nn import EMLP

    nets = [m for part in (agent.actor, agent.critic, agent.critic_target) for m in part.modules()
            if isinstance(m, EMLP)]
    for m in nets:
        m.compile()
    return len(nets)


def acting(cfg: dict):
    """The context of every ``agent.act`` call: compiled networks run eagerly there."""
    import contextlib

    import torch

    return torch.compiler.set_stance("force_eager") if cfg["compile"] else contextlib.nullcontext()


def evaluate(agent, env, episodes: int, seed: int, device,
             visited: list | None = None) -> tuple[list[float], list[int]]:
    """Returns and lengths of ``episodes`` deterministic episodes, the first reset seeded with ``seed``;
    the observations acted on are appended to ``visited`` if given."""
    import numpy as np
    import torch

    from rpp.nn import frozen_weights
    from rpp.rl.envs import to_env_action

    returns, lengths = [], []
    obs, _ = env.reset(seed=seed)
    with torch.no_grad(), frozen_weights():  # no update during evaluation: assemble the weights once
        for _ in range(episodes):
            ret, n = _episode(agent, env, obs, device, to_env_action, visited)
            returns.append(ret)
            lengths.append(n)
            obs, _ = env.reset()
    return returns, lengths


def _episode(agent, env, obs, device, to_env_action, visited=None) -> tuple[float, int]:
    import numpy as np
    import torch

    done, ret, n = False, 0.0, 0
    while not done:
        if visited is not None:
            visited.append(obs)
        a = agent.act(torch.as_tensor(obs, dtype=torch.float32, device=device)[None], deterministic=True)
        obs, r, term, trunc, _ = env.step(to_env_action(env, a[0].cpu().numpy().astype(np.float64)))
        ret, n, done = ret + float(r), n + 1, term or trunc
    return ret, n


def run(cfg: dict, log) -> dict:
    import numpy as np
    import torch

    from rpp.rl import symmetries
    from rpp.nn import frozen_weights
    from rpp.rl.envs import get_state, make, set_state, to_env_action
    from rpp.rl.networks import critic_invariance_error, free_fraction, policy_equivariance_error
    from rpp.rl.replay import ReplayBuffer

    seed, total, start_steps = cfg["seed"], cfg["total_steps"], cfg["start_steps"]
    device = torch.device(log.device)
    torch.manual_seed(seed)
    sym = symmetries.get(cfg["env"], variant=cfg["variant"])
    # the networks' observation: RPP networks take their features from either (sym.features)
    env_kwargs = sym.original_kwargs if cfg["mlp_inputs"] == "original" else sym.env_kwargs
    env, eval_env = make(cfg["env"], **env_kwargs), make(cfg["env"], **env_kwargs)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = build_agent(cfg, sym, obs_dim, action_dim, device)
    buffer = ReplayBuffer(obs_dim, action_dim, cfg["buffer_size"] or total, device)
    sample_gen = torch.Generator().manual_seed(seed + 1)
    log.set_total(total)

    # the loop's state; a checkpoint holds all of it
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    s = {"step": 0, "episode_return": 0.0, "episode_length": 0, "episodes": 0, "evals": 0, "best": -math.inf,
         "last_eval": math.nan, "wall": 0.0}  # plain Python numbers: checkpoints load as data only
    saved = log.load_checkpoint()
    if saved is not None:
        agent.load_training_state(saved["agent"])
        buffer = ReplayBuffer.load(log.checkpoint_dir / saved["buffer_file"], device, buffer.capacity)
        sample_gen.set_state(saved["sample_gen"])
        set_state(env, saved["env"])
        torch.set_rng_state(saved["torch_rng"])
        obs, s = np.asarray(saved["obs"]), saved["loop"]

    def checkpoint() -> None:
        name = f"replay-{s['step']}.npz"
        buffer.save(log.checkpoint_dir / name)
        log.save_checkpoint({"agent": agent.training_state(), "buffer_file": name, "sample_gen": sample_gen.get_state(),
                             "env": get_state(env), "torch_rng": torch.get_rng_state(),
                             "obs": torch.from_numpy(np.asarray(obs, dtype=np.float64)), "loop": dict(s)})
        # keep the buffers of this checkpoint and the previous one (the fallback if this one is damaged)
        files = sorted(log.checkpoint_dir.glob("replay-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
        for old in files[:-3]:  # (a third: a checkpoint skipped while the database could not be written)
            old.unlink(missing_ok=True)

    t_log, steps_at_log = time.perf_counter(), s["step"]
    info = None
    while s["step"] < total:
        if log.should_stop():
            checkpoint()
            return {}
        step = s["step"]
        # 9,999 uniform random actions (the original's i < start_training with i from 1), then the policy
        if step + 1 < start_steps:
            action = env.action_space.sample().astype(np.float64)
            action = 2.0 * (action - env.action_space.low) / (env.action_space.high - env.action_space.low) - 1.0
        else:
            with acting(cfg):
                a = agent.act(torch.as_tensor(obs, dtype=torch.float32, device=device)[None])
            action = a[0].cpu().numpy().astype(np.float64)
        next_obs, reward, terminated, truncated, _ = env.step(to_env_action(env, action))
        buffer.add(obs, action, reward, next_obs, terminated, terminated or truncated)
        s["episode_return"] += float(reward)
        s["episode_length"] += 1
        if terminated or truncated:
            log.log(step, episode_return=s["episode_return"], episode_length=s["episode_length"])
            s["episodes"] += 1
            s["episode_return"], s["episode_length"] = 0.0, 0
            obs, _ = env.reset()
        else:
            obs = next_obs

        if step + 1 >= start_steps:
            info = agent.update(buffer.sample(cfg["batch_size"], sample_gen))
        s["step"] = step + 1

        if s["step"] % cfg["log_every"] == 0 and info is not None:
            now = time.perf_counter()
            s["wall"] += now - t_log
            rates = {"steps_per_s": (s["step"] - steps_at_log) / max(now - t_log, 1e-9)}
            t_log, steps_at_log = now, s["step"]
            extra = {}
            if cfg["model"] in FREE_PATH_MODELS:
                extra["actor_free_fraction"] = free_fraction(agent.actor)
            if cfg["model"] == "rpp_policy_critic":
                extra["critic_free_fraction"] = free_fraction(agent.critic)
            log.log(step, **{k: float(v) for k, v in info.items()}, alpha=agent.alpha, **rates, **extra)
        if s["step"] % cfg["eval_every"] == 0 or s["step"] == total:
            visited = []
            with acting(cfg), frozen_weights():  # the episodes and the equivariance check share one assembly
                returns, lengths = evaluate(agent, eval_env, cfg["eval_episodes"], seed + 10_000 + s["evals"],
                                            device, visited)
                states = np.stack(visited)
                equiv_err = policy_equivariance_error(agent.actor, sym, states)
                # at the deterministic actions: no draw from the policy's random stream
                actions = agent.act(torch.as_tensor(states, dtype=torch.float32, device=device), deterministic=True)
                critic_err = critic_invariance_error(agent.critic, sym, states, actions.cpu().numpy())
            s["evals"] += 1
            s["last_eval"] = float(np.mean(returns))
            s["best"] = float(max(s["best"], s["last_eval"]))
            extra = {k: v for k, v in (("eval_equiv_err", equiv_err), ("eval_critic_equiv_err", critic_err))
                     if not math.isnan(v)}
            log.log(step, eval_return=s["last_eval"], eval_return_std=float(np.std(returns)),
                    eval_length=float(np.mean(lengths)), **extra)
            t_log = time.perf_counter()  # evaluation time is not counted in steps/s
        if cfg["checkpoint_every"] and s["step"] % cfg["checkpoint_every"] == 0 and s["step"] < total:
            checkpoint()

    s["wall"] += time.perf_counter() - t_log
    summary = {"final_return": s["last_eval"], "best_return": float(s["best"]), "steps": s["step"],
               "episodes": s["episodes"], "train_wall_s": s["wall"],
               "actor_params": sum(p.numel() for p in agent.actor.parameters()),
               "critic_params": sum(p.numel() for p in agent.critic.parameters())}
    publish = cfg["publish_buffer"] if cfg["publish_buffer"] is not None else cfg["model"] == "mlp"
    if publish:
        path = log.checkpoint_dir.parent / "replay_buffer.npz"
        buffer.save(path)
        log.artefact("replay_buffer", path)
    for old in log.checkpoint_dir.glob("replay-*.npz"):  # the finished job needs no resume state
        old.unlink(missing_ok=True)
    return summary


def check(cfg: dict) -> None:
    """At submit: options the model cannot take."""
    if cfg["model"] not in ("mlp", *FREE_PATH_MODELS) and cfg["rpp_init"] != "ours":
        raise ValueError(f"'original' needs a free path, and {cfg['model']}'s EMLP networks have none")


EXPERIMENT = Experiment(
    name="mujoco_sac",
    doc="SAC on MuJoCo v5 envs: MLP vs RPP-EMLP policy (and critic)",
    run=run,
    params={
        "env": Param("str", "Hopper-v5", "gymnasium env id", choices=ENVS),
        "model": Param("str", "mlp", "mlp, rpp_policy (RPP actor), rpp_policy_critic (RPP actor and critics), "
                                     "emlp_policy (EMLP actor: the RPP actor without its free path) or "
                                     "emlp_policy_critic (EMLP actor and critics)",
                       choices=MODELS),
        "variant": Param("str", "verified", "symmetry reps: verified (checked in the simulator) or paper",
                         choices=("verified", "paper")),
        "total_steps": Param("int", 1_000_000, "environment steps", min=1),
        "start_steps": Param("int", 10_000, "steps of uniform random actions before learning", min=1),
        "batch_size": Param("int", 256, "minibatch size", min=1),
        "hidden": Param("list", [256, 256], "hidden sizes of the MLPs (the RPP nets use one block per entry)"),
        "lr": Param("float", 3e-4, "Adam learning rate of actor, critics and temperature", min=0),
        "adam_betas": Param("str", "auto", "auto: (0.5, 0.999) for RPP models, (0.9, 0.999) for mlp; gan; default",
                            choices=("auto", "gan", "default")),
        "gamma": Param("float", 0.99, "discount", min=0),
        "tau": Param("float", 0.005, "Polyak rate of the target critics (Table 4)", min=0),
        "grad_clip": Param("float", 0.5, "global gradient-norm clip per optimiser (0: none)", min=0),
        "init_temperature": Param("float", 1.0, "initial alpha", min=0),
        "target_entropy": Param("float", None, "default: -|A| / 2 (the original's)"),
        "actor_equiv_wd": Param("float", 1e-6, "the original's policy weight decay on the equivariant path", min=0),
        "actor_basic_wd": Param("float", 1e-6, "the original's policy weight decay on the free path", min=0),
        "critic_equiv_wd": Param("float", 0.0, "RPP (or EMLP) critic's equivariant-path weight decay", min=0),
        "critic_basic_wd": Param("float", 0.0, "RPP critic's free-path weight decay", min=0),
        "mlp_inputs": Param("str", "state", "what the MLP networks see: state (the observation the RPP networks "
                                            "take their features from; Humanoid: 45 entries) or original (what the "
                                            "original's MLPs saw: Humanoid also cinert, cvel, qfrc_actuator, 270 "
                                            "entries; the other envs the same as state)",
                            choices=("state", "original"), since="0.6"),
        "bilinear_rank": Param("int", 1, "rank of the RPP blocks' bilinear layers (0: emlp's full family, as the "
                                         "original; Hopper's RPP critic then costs 2.4x per forward + backward)",
                               min=0, since="0.6"),
        "equiv_adam": Param("str", "coefficients", "where Adam keeps its moments for the RPP networks' "
                                                   "equivariant layers: coefficients (in their orthonormal basis) "
                                                   "or dense (the weight entries, as the original's Adam on the "
                                                   "full matrices it projects: rpp.optim.ProjectedAdam)",
                            choices=("coefficients", "dense"), since="0.6"),
        "rpp_init": Param("str", "ours", "how the RPP networks' linear layers start: ours (orthogonal, projected; "
                          "zero free bias) or original (rpp/flax.py's lecun-normal with the output size as fan-in, "
                          "zero equivariant bias: an RPP critic's Q starts ~6x wider on Hopper)",
                          choices=("ours", "original"), since="0.7"),
        "small_init": Param("bool", True, "start the actor's output layer 100x smaller"),
        "buffer_size": Param("int", None, "replay capacity (default: total_steps)"),
        "eval_every": Param("int", 10_000, "steps between evaluations", min=1),
        "eval_episodes": Param("int", 10, "deterministic episodes per evaluation", min=1),
        "log_every": Param("int", 1000, "steps between training-metric rows", min=1),
        "checkpoint_every": Param("int", 10_000, "steps between checkpoints (0: never)", min=0),
        "publish_buffer": Param("bool", None, "register the final replay buffer as artefact replay_buffer "
                                              "(default: for the mlp baseline)"),
        "compile": Param("bool", False, "torch.compile the RPP networks' updates (Hopper, 1 thread: 1.23x "
                                        "(rpp_policy) and 1.14x (rpp_policy_critic) env steps/s after ~30 s of "
                                        "compiling; equal to an eager run to rounding, not bit for bit; MLPs stay "
                                        "eager: compiled they were slower)",
                         since="0.3"),
    },
    check=check,
    check_key="rpp_init",
)
