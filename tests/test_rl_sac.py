"""rpp.rl's SAC pieces: the tanh-Gaussian, one update step, the replay file, exact env state, RPP actors."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

from rpp.experiments import get  # noqa: E402
from rpp.experiments.mujoco_sac import build_agent  # noqa: E402
from rpp.rl import symmetries  # noqa: E402
from rpp.rl.envs import get_state, make, set_state  # noqa: E402
from rpp.rl.networks import MLPActor, MLPTwinQ, std_from_raw, tanh_gaussian  # noqa: E402
from rpp.rl.replay import ReplayBuffer, load_transitions  # noqa: E402
from rpp.rl.sac import SAC  # noqa: E402


def test_tanh_gaussian_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    mean, std = torch.randn(64, 3, dtype=torch.float64) * 2, torch.rand(64, 3, dtype=torch.float64) + 0.1
    gen = torch.Generator().manual_seed(1)
    a, logp = tanh_gaussian(mean, std, gen)
    eps = torch.randn(mean.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    u = mean + std * eps
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Independent(torch.distributions.Normal(mean, std), 1),
        [torch.distributions.TanhTransform()])
    torch.testing.assert_close(a, torch.tanh(u))
    torch.testing.assert_close(logp, dist.log_prob(torch.tanh(u)), rtol=1e-6, atol=1e-6)
    assert a.abs().max() < 1


def test_std_is_clipped_softplus():
    raw = torch.tensor([-100.0, 0.0, 100.0])
    torch.testing.assert_close(std_from_raw(raw), torch.tensor([math.exp(-10), math.log(2), math.exp(2)]))


def _batch(n=64, obs=5, act=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(n, obs, generator=g), "action": torch.rand(n, act, generator=g) * 2 - 1,
            "reward": torch.randn(n, generator=g), "next_obs": torch.randn(n, obs, generator=g),
            "terminated": (torch.rand(n, generator=g) < 0.2).float(), "episode_end": torch.zeros(n)}


def test_update_order_targets_and_frozen_critic():
    torch.manual_seed(0)
    agent = SAC(MLPActor(5, 2, (16, 16)), MLPTwinQ(5, 2, (16, 16)), 2, generator=torch.Generator().manual_seed(0))
    batch = _batch()
    tgt0 = [p.clone() for p in agent.critic_target.parameters()]
    critic_before = [p.clone() for p in agent.critic.parameters()]
    # the critic loss by hand, with the generator state the update will use
    gen_state = agent.generator.get_state()
    with torch.no_grad():
        m, s = agent.actor(batch["next_obs"])
        a2, lp2 = tanh_gaussian(m, s, torch.Generator().set_state(gen_state))
        nq = agent.critic_target(batch["next_obs"], a2).min(0).values
        target = batch["reward"] + 0.99 * (1 - batch["terminated"]) * (nq - 1.0 * lp2)
        want = ((agent.critic(batch["obs"], batch["action"]) - target) ** 2).mean(1).sum()
    info = agent.update(batch)
    torch.testing.assert_close(info["critic_loss"], want)
    # targets moved exactly tau of the way to the *updated* critics
    for t0, t1, c in zip(tgt0, agent.critic_target.parameters(), agent.critic.parameters()):
        torch.testing.assert_close(t1, t0 + 0.005 * (c - t0))
    # the actor step left the critics (their values and gradients) as the critic step made them
    assert all(p.grad is not None for p in agent.critic.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(critic_before, agent.critic.parameters()))
    # temperature: alpha * (entropy - target), target -|A|/2 = -1
    assert agent.target_entropy == -1.0
    assert agent.alpha != 1.0


def test_gradient_clipping_bounds_each_optimizer():
    agent = SAC(MLPActor(5, 2, (16, 16)), MLPTwinQ(5, 2, (16, 16)), 2, generator=torch.Generator().manual_seed(0))
    batch = _batch()
    batch["reward"] = batch["reward"] * 1e4  # huge critic gradients
    agent.update(batch)
    norm = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in agent.critic.parameters()]))
    assert norm <= 0.5 + 1e-5


@pytest.mark.parametrize("clip", [0.5, 1e-4, None])
def test_temperature_step_equals_its_autograd_form(clip):
    """The temperature's gradient is set directly (no autograd pass for one scalar): the same
    log-alpha, bit for bit, as backward + clip_grad_norm_ + the same Adam, step after step."""
    from rpp.rl.sac import SACConfig

    agent = SAC(MLPActor(5, 2, (16, 16)), MLPTwinQ(5, 2, (16, 16)), 2, SACConfig(grad_clip=clip),
                generator=torch.Generator().manual_seed(0))
    log_alpha = torch.nn.Parameter(agent.log_alpha.detach().clone())
    opt = torch.optim.Adam([log_alpha], lr=3e-4, eps=1e-8, fused=True)
    for i in range(8):
        batch = _batch(seed=i)
        batch["reward"] = batch["reward"] * 10 ** (i % 4)
        gen_state = agent.generator.get_state()
        with torch.no_grad():  # the entropy the update will measure: same actor, same draws
            g = torch.Generator().set_state(gen_state)
            tanh_gaussian(*agent.actor(batch["next_obs"]), g)
        actor_before = [p.detach().clone() for p in agent.actor.parameters()]
        agent.update(batch)
        with torch.no_grad():
            saved = [p.detach().clone() for p in agent.actor.parameters()]
            for p, v in zip(agent.actor.parameters(), actor_before):
                p.copy_(v)
            entropy = -tanh_gaussian(*agent.actor(batch["obs"]), g)[1].mean()
            for p, v in zip(agent.actor.parameters(), saved):
                p.copy_(v)
        opt.zero_grad()
        (log_alpha.exp() * (entropy - agent.target_entropy)).backward()
        if clip is not None:
            torch.nn.utils.clip_grad_norm_([log_alpha], clip, foreach=True)
        opt.step()
        assert torch.equal(agent.log_alpha.detach(), log_alpha.detach()), i
    assert agent.alpha != 1.0


@pytest.mark.parametrize("max_norm", [0.5, None])
def test_fused_step_equals_clip_grad_norm_and_adam_bit_for_bit(max_norm):
    """SAC's optimiser step (rpp.rl.sac._FusedStep, the fused kernels without torch's per-call Python) is
    clip_grad_norm_ + Adam(fused=True).step(): through its first step (torch's), a reloaded state, a
    changed learning rate, and a missing gradient (torch's again)."""
    from rpp.rl.sac import _FusedStep

    torch.manual_seed(0)
    shapes = [(7, 3), (3,), (2, 4, 5), ()]
    ours = [torch.nn.Parameter(torch.randn(s)) for s in shapes]
    ref = [torch.nn.Parameter(p.detach().clone()) for p in ours]
    kw = {"lr": 3e-4, "betas": (0.5, 0.999), "eps": 1e-8, "fused": True}
    opt, ref_opt = torch.optim.Adam(ours, **kw), torch.optim.Adam(ref, **kw)
    step = _FusedStep(opt, ours)
    assert step.fast
    for i in range(12):
        grads = [torch.randn(s) * 10 ** (i % 3) for s in shapes]
        if i == 7:
            grads[1] = None  # a parameter the loss did not reach
        for ps, o in ((ours, opt), (ref, ref_opt)):
            o.zero_grad(set_to_none=True)
            for p, g in zip(ps, grads):
                p.grad = None if g is None else g.clone()
        if i == 4:  # a resume: load_state_dict makes new state tensors
            opt.load_state_dict(copy.deepcopy(ref_opt.state_dict()))  # (state_dict() shares its tensors)
        if i == 9:
            for o in (opt, ref_opt):
                o.param_groups[0]["lr"] = 1e-3
        step(max_norm)
        if max_norm is not None:
            torch.nn.utils.clip_grad_norm_(ref, max_norm, foreach=True)
        ref_opt.step()
        for a, b in zip(ours, ref):
            assert torch.equal(a, b), i
        for a, b in zip(ours, ref):
            assert all(torch.equal(opt.state[a][k], ref_opt.state[b][k]) for k in ("exp_avg", "exp_avg_sq", "step")), i
    assert not _FusedStep(torch.optim.Adam(ours, lr=1e-3), ours).fast  # unfused: torch's calls
    assert not _FusedStep(torch.optim.SGD(ours, lr=1e-3), ours).fast


def test_replay_buffer_file_round_trip_and_wraparound(tmp_path):
    buf = ReplayBuffer(3, 2, capacity=5)
    for i in range(7):
        buf.add(np.full(3, i), np.full(2, -i), float(i), np.full(3, i + 1), i == 3, i in (3, 6))
    assert len(buf) == 5
    buf.save(tmp_path / "b.npz")
    arrays = load_transitions(tmp_path / "b.npz")
    assert arrays["reward"].tolist() == [2, 3, 4, 5, 6]  # oldest first
    assert arrays["obs"].dtype == np.float32 and arrays["terminated"].tolist() == [0, 1, 0, 0, 0]
    back = ReplayBuffer.load(tmp_path / "b.npz")
    for k, v in back.arrays().items():
        np.testing.assert_array_equal(v, arrays[k])
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    s1 = ReplayBuffer.load(tmp_path / "b.npz").sample(8, g1)
    s2 = ReplayBuffer.load(tmp_path / "b.npz").sample(8, g2)
    assert all(torch.equal(s1[k], s2[k]) for k in s1)
    with np.load(tmp_path / "b.npz", allow_pickle=False) as z:  # loads without unpickling anything
        assert set(z.files) >= {"obs", "action", "reward", "next_obs", "terminated", "episode_end"}


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Ant-v5", "Humanoid-v5"])
def test_env_state_restore_is_exact(env_id):
    sym = symmetries.get(env_id)
    env, twin = make(env_id, **sym.env_kwargs), make(env_id, **sym.env_kwargs)
    env.reset(seed=0)
    twin.reset(seed=5)
    env.action_space.seed(0)
    for _ in range(30):
        env.step(env.action_space.sample())
    set_state(twin, get_state(env))
    assert np.array_equal(env.action_space.sample(), twin.action_space.sample())  # the random streams too
    for _ in range(40):
        a = env.action_space.sample()
        o1, r1, t1, tr1, _ = env.step(a)
        o2, r2, t2, tr2, _ = twin.step(a)
        assert np.array_equal(o1, o2) and r1 == r2 and (t1, tr1) == (t2, tr2)
        if t1 or tr1:
            break


@pytest.mark.parametrize("model", ["mlp", "rpp_policy"])
def test_humanoid_mlps_see_what_the_original_s_saw(tmp_path, model):
    """``mlp_inputs: original``: on Humanoid the MLP networks get the 270-entry observation (cinert, cvel and
    qfrc_actuator too, as the original's raw v2 one); ``state`` (the default) the RPP networks' 45 entries;
    the RPP actor takes the same features from either. The replay buffer holds what the networks saw."""
    from rpp.experiments import PrintLogger

    exp = get("mujoco_sac")
    small = {"env": "Humanoid-v5", "model": model, "hidden": [16, 16], "batch_size": 8, "total_steps": 40,
             "start_steps": 20, "eval_every": 40, "eval_episodes": 1, "log_every": 20, "checkpoint_every": 0,
             "publish_buffer": True}
    out = {}
    for inputs in ("state", "original"):
        log = PrintLogger(tmp_path / inputs / "checkpoint", every=10**9)
        out[inputs] = exp.run(exp.validate({**small, "mlp_inputs": inputs}), log)
        with np.load(tmp_path / inputs / "replay_buffer.npz") as f:
            assert f["obs"].shape[1] == {"state": 45, "original": 270}[inputs]
            assert f["next_obs"].shape[1] == f["obs"].shape[1]
    # the twin MLP critics' first layers: 2 x 16 x (obs + 17 actions) weights
    assert out["original"]["critic_params"] - out["state"]["critic_params"] == 2 * 16 * (270 - 45)
    if model == "mlp":
        assert out["original"]["actor_params"] - out["state"]["actor_params"] == 16 * (270 - 45)
    else:
        assert out["original"]["actor_params"] == out["state"]["actor_params"]
    assert exp.identity(exp.validate(small)) == exp.identity(exp.validate({**small, "mlp_inputs": "state"}))
    assert exp.identity(exp.validate(small)) != exp.identity(exp.validate({**small, "mlp_inputs": "original"}))


def test_full_bilinear_family_is_the_original_s_and_trains():
    """``bilinear_rank: 0``: every RPP block's bilinear layer spans emlp's full family (more parameters than
    rank 1), the stacked twin critics still equal the two networks one by one, and an update runs."""
    from rpp.nn import BiLinear

    sym = symmetries.get("Walker2d-v5")
    agents = {}
    for rank in (1, 0):
        cfg = get("mujoco_sac").validate({"env": "Walker2d-v5", "model": "rpp_policy_critic", "bilinear_rank": rank})
        torch.manual_seed(0)
        agents[rank] = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    layers = {r: [m for m in a.modules() if isinstance(m, BiLinear)] for r, a in agents.items()}
    assert len(layers[0]) == len(layers[1]) == 10  # 2 blocks each: actor, two critics, their two targets
    assert {m.rank for m in layers[0]} == {None} and {m.rank for m in layers[1]} == {1}
    for full, one in zip(layers[0], layers[1]):
        assert sum(p.numel() for p in full.parameters()) > sum(p.numel() for p in one.parameters())
    agent = agents[0]
    batch = _batch(n=32, obs=sym.obs_dim, act=sym.action_dim)
    with torch.no_grad():
        x = torch.cat([sym.features(batch["obs"]), sym.actions_from_env(batch["action"])], -1)
        one_by_one = torch.stack([q(x).squeeze(-1) for q in agent.critic.q])
        torch.testing.assert_close(agent.critic(batch["obs"], batch["action"]), one_by_one, rtol=1e-5, atol=1e-6)
    info = agent.update(batch)
    assert all(torch.isfinite(v) for v in info.values())


def test_dense_adam_moments_are_the_original_s_and_resume():
    """``equiv_adam: dense``: the RPP networks' equivariant layers get ProjectedAdam (dense moments, as the
    original's Adam on projected full matrices), the MLPs keep the fused Adam; updates differ from the
    coefficient form, and a checkpointed agent continues exactly."""
    from rpp.optim import ProjectedAdam

    sym = symmetries.get("Hopper-v5")
    batch = _batch(n=32, obs=sym.obs_dim, act=sym.action_dim)
    agents = {}
    for model in ("rpp_policy", "rpp_policy_critic"):
        for form in ("coefficients", "dense"):
            cfg = get("mujoco_sac").validate({"env": "Hopper-v5", "model": model, "equiv_adam": form})
            torch.manual_seed(0)
            agents[model, form] = agent = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
            for _ in range(3):
                info = agent.update(batch)
            assert all(torch.isfinite(v) for v in info.values())
    assert type(agents["rpp_policy", "dense"].actor_opt) is ProjectedAdam
    assert type(agents["rpp_policy", "dense"].critic_opt) is torch.optim.Adam  # MLP critics
    assert type(agents["rpp_policy_critic", "dense"].critic_opt) is ProjectedAdam
    assert type(agents["rpp_policy_critic", "coefficients"].actor_opt) is torch.optim.Adam
    a, b = (agents["rpp_policy_critic", f].actor.state_dict() for f in ("coefficients", "dense"))
    assert any(not torch.allclose(a[k], b[k]) for k in a if "coeff" in k)

    agent = agents["rpp_policy_critic", "dense"]
    saved = copy.deepcopy(agent.training_state())
    straight = [agent.update(batch)["critic_loss"] for _ in range(2)]
    cfg = get("mujoco_sac").validate({"env": "Hopper-v5", "model": "rpp_policy_critic", "equiv_adam": "dense"})
    again = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    again.load_training_state(saved)
    assert [again.update(batch)["critic_loss"] for _ in range(2)] == straight
    first = next(m for m in again.actor.modules() if hasattr(m, "weight_basis"))
    assert again.actor_opt.state[first.weight_coeff]["exp_avg"].shape == (first.out_features, first.in_features)


def test_original_init_draws_the_flax_layers_variances():
    """``rpp_init: original``: each RPP linear layer's equivariant coefficients (an orthonormal basis of a
    projected lecun-normal ``w``) have variance ``1 / out``, its free weight and bias ``1e-6 / out``, its
    equivariant bias is zero; the actor's head reads ``|A|`` as the fan-in (two flax heads) and starts
    100x smaller; draws are truncated at two sigmas; the gates' free weights stay at 1e-3."""
    from rpp.nn import RPPGatedNonlinearity, RPPLinear

    sym = symmetries.get("Hopper-v5")
    agents = {}
    for init in ("ours", "original"):
        cfg = get("mujoco_sac").validate({"env": "Hopper-v5", "model": "rpp_policy_critic", "rpp_init": init})
        torch.manual_seed(0)
        agents[init] = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    agent = agents["original"]
    critic_layers = [m for m in agent.critic.q[0].modules() if isinstance(m, RPPLinear)]
    actor_layers = [m for m in agent.actor.modules() if isinstance(m, RPPLinear)]
    assert len(critic_layers) == len(actor_layers) == 3
    cases = [(m, m.out_features, 1.0) for m in critic_layers + actor_layers[:-1]]
    cases.append((actor_layers[-1], sym.action_dim, 0.01))
    for m, fan, scale in cases:
        var, n = scale**2 / fan, m.weight_basic.numel()
        tol = 4 * math.sqrt(2 / n) + 0.05  # sampling error of a variance estimate, and the truncation
        assert abs(m.weight_basic.double().pow(2).mean().item() / (1e-6 * var) - 1) < tol
        assert m.weight_basic.abs().max().item() <= 2 * 1e-3 * math.sqrt(var) / 0.8796 * 1.0001
        if m.weight_coeff.numel() >= 50:
            assert abs(m.weight_coeff.double().pow(2).mean().item() / var - 1) < 4 * math.sqrt(2 / m.weight_coeff.numel()) + 0.05
        assert m.bias_coeff.abs().max().item() == 0.0
        assert 0 < m.bias_basic.abs().max().item() <= 2 * 1e-3 * scale / math.sqrt(fan) / 0.8796 * 1.0001
    ours_head = [m for m in agents["ours"].critic.q[0].modules() if isinstance(m, RPPLinear)][-1]
    head = critic_layers[-1]
    assert head.out_features == 1  # orthogonal unit rows start ~16x smaller than lecun with fan-in 1:
    assert head.weight_coeff.pow(2).mean() > 10 * ours_head.weight_coeff.pow(2).mean()
    gates = [[m.weight_basic for m in agents[i].modules() if isinstance(m, RPPGatedNonlinearity)] for i in agents]
    assert len(gates[0]) == 10 and all(torch.equal(x, y) for x, y in zip(*gates))  # 1e-3 in both
    with pytest.raises(ValueError, match="init must be one of"):
        from rpp.rl.networks import RPPActor
        RPPActor(sym, init="flax")
    with pytest.raises(ValueError, match="rpp_init"):
        get("mujoco_sac").validate({"env": "Hopper-v5", "rpp_init": "flax"})


@pytest.mark.parametrize("env_id", ["Walker2d-v5", "Humanoid-v5"])
def test_policy_equivariance_error_is_zero_only_for_an_equivariant_policy(env_id):
    """policy_equivariance_error: ~0 (float32 rounding) for an RPP actor with its free path off, clearly
    not for one with a free path of the equivariant path's size or for an MLP actor; NaN for an MLP fed
    Humanoid's 270-entry observation (the reps cover 45 of them)."""
    from rpp.rl.networks import policy_equivariance_error, rel_err

    assert rel_err(torch.ones(3), torch.ones(3)) == 0.0 and rel_err(torch.ones(3), -torch.ones(3)) == 1.0
    sym = symmetries.get(env_id)
    obs = np.random.default_rng(0).normal(size=(64, sym.obs_dim))
    cfg = get("mujoco_sac").validate({"env": env_id, "model": "rpp_policy", "small_init": False})
    torch.manual_seed(0)
    agent = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    agent.actor.net.zero_free_()
    assert policy_equivariance_error(agent.actor, sym, obs) < 1e-5
    with torch.no_grad():
        for m in agent.actor.modules():
            if hasattr(m, "weight_basic") and m.weight_basic.dim() == 2:
                m.weight_basic.normal_(0, 1 / math.sqrt(m.in_features))
    assert policy_equivariance_error(agent.actor, sym, obs) > 0.05
    mlp = MLPActor(sym.obs_dim, sym.action_dim, small_init=False)
    assert policy_equivariance_error(mlp, sym, obs) > 0.05
    if sym.original_obs_dim != sym.obs_dim:
        wide = MLPActor(sym.original_obs_dim, sym.action_dim)
        assert math.isnan(policy_equivariance_error(wide, sym, np.zeros((4, sym.original_obs_dim))))


@pytest.mark.parametrize("env_id", ["Walker2d-v5", "Humanoid-v5"])
def test_critic_invariance_error_is_zero_only_for_invariant_critics(env_id):
    """critic_invariance_error: ~0 for RPP critics with their free paths off (and for EMLP critics), clearly
    not with free paths of the equivariant path's size or for MLP critics; NaN for MLP critics fed
    Humanoid's 270-entry observation."""
    from rpp.rl.networks import RPPTwinQ, critic_invariance_error

    sym = symmetries.get(env_id)
    rng = np.random.default_rng(0)
    obs, act = rng.normal(size=(64, sym.obs_dim)), rng.uniform(-1, 1, size=(64, sym.action_dim))
    torch.manual_seed(0)
    rpp, emlp = RPPTwinQ(sym), RPPTwinQ(sym, free_path=False)
    for q in rpp.q:
        q.zero_free_()
    assert critic_invariance_error(rpp, sym, obs, act) < 1e-5
    assert critic_invariance_error(emlp, sym, obs, act) < 1e-5
    with torch.no_grad():
        for m in rpp.modules():
            if hasattr(m, "weight_basic") and m.weight_basic.dim() == 2:
                m.weight_basic.normal_(0, 1 / math.sqrt(m.in_features))
    assert critic_invariance_error(rpp, sym, obs, act) > 0.05
    assert critic_invariance_error(MLPTwinQ(sym.obs_dim, sym.action_dim), sym, obs, act) > 0.05
    # centred: against Q's spread over the states, not its rms; a common offset changes only the plain one
    plain, centred = (critic_invariance_error(rpp, sym, obs, act, c) for c in (False, True))
    with torch.no_grad():
        for q in rpp.q:
            q.network[-1].bias_coeff.add_(100.0)  # Q + 100 everywhere: as invariant as before
    assert critic_invariance_error(rpp, sym, obs, act) < plain / 10
    assert critic_invariance_error(rpp, sym, obs, act, centered=True) == pytest.approx(centred, rel=1e-4)
    if sym.original_obs_dim != sym.obs_dim:
        wide = MLPTwinQ(sym.original_obs_dim, sym.action_dim)
        assert math.isnan(critic_invariance_error(wide, sym, np.zeros((4, sym.original_obs_dim)), act[:4]))


@pytest.mark.parametrize("env_id,extra", [("Hopper-v5", {}), ("Walker2d-v5", {}),
                                          ("Hopper-v5", {"bilinear_rank": 0}), ("Walker2d-v5", {"bilinear_rank": 0}),
                                          ("Walker2d-v5", {"rpp_init": "original"})],
                         ids=["Hopper", "Walker2d", "Hopper-full", "Walker2d-full", "Walker2d-original-init"])
def test_rpp_actor_mean_is_equivariant_with_the_free_path_off(env_id, extra):
    """With its free path zeroed, the RPP actor's mean commutes with the group (and the paper's
    pseudoscalar/permutation action layout is applied in the env's order), with either bilinear family
    and either initialisation (the original's: the head's two flax heads are one map here)."""
    sym = symmetries.get(env_id)
    cfg = get("mujoco_sac").validate({"env": env_id, "model": "rpp_policy", **extra})
    torch.set_default_dtype(torch.float64)
    try:
        agent = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    finally:
        torch.set_default_dtype(torch.float32)
    agent.actor.net.zero_free_()
    obs = np.random.default_rng(0).normal(size=(16, sym.obs_dim))
    for _, g in sym.check_elements():
        with torch.no_grad():
            m1 = agent.actor(torch.as_tensor(sym.transform_obs(obs, g)))[0].numpy()
            m0 = agent.actor(torch.as_tensor(obs))[0].numpy()
        np.testing.assert_allclose(m1, sym.transform_actions(m0, g), atol=1e-9)
        assert np.abs(m0).max() > 1e-6  # a mean that is not (near) zero


def test_frozen_weights_are_built_once_and_never_outlive_the_block(monkeypatch):
    """Evaluation assembles the RPP actor's weights once; after the block, an update is always seen."""
    from rpp.nn import HomBasis, frozen_weights

    sym = symmetries.get("Hopper-v5")
    cfg = get("mujoco_sac").validate({"env": "Hopper-v5", "model": "rpp_policy_critic"})
    agent = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    obs = torch.randn(4, sym.obs_dim)
    calls = []
    real = HomBasis.assemble
    monkeypatch.setattr(HomBasis, "assemble", lambda self, c: calls.append(1) or real(self, c))
    with frozen_weights():
        a0 = agent.act(obs, deterministic=True)
        n_first = len(calls)
        assert torch.equal(a0, agent.act(obs, deterministic=True))
        assert len(calls) == n_first > 0  # the second call assembled nothing
    agent.update(_batch(obs=sym.obs_dim, act=sym.action_dim))  # fused Adam: no version bump to rely on
    with frozen_weights():
        a1 = agent.act(obs, deterministic=True)
    with torch.enable_grad():
        fresh = torch.tanh(agent.actor(obs)[0]).detach()
    assert not torch.equal(a0, a1)
    torch.testing.assert_close(a1, fresh, rtol=0, atol=1e-6)
    # inside a block, an in-place (version-bumping) change is seen too: the targets' Polyak step
    with frozen_weights():
        q0 = agent.critic_target(obs, a1)
        with torch.no_grad():
            torch._foreach_lerp_(agent._target_params, agent._critic_params, 0.5)
        q1 = agent.critic_target(obs, a1)
    with torch.enable_grad():
        q_fresh = agent.critic_target(obs, a1).detach()
    assert not torch.equal(q0, q1)
    torch.testing.assert_close(q1, q_fresh, rtol=0, atol=1e-5)


def test_policy_is_assembled_once_per_actor_step(monkeypatch):
    """Between two actor steps the RPP actor's weights are assembled once, for every env step's action
    and the next update's target; after a step, a load_state_dict or a move the new weights are seen."""
    from rpp.nn import HomBasis

    sym = symmetries.get("Hopper-v5")
    cfg = get("mujoco_sac").validate({"env": "Hopper-v5", "model": "rpp_policy"})
    torch.manual_seed(0)
    agent = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    obs = torch.randn(3, sym.obs_dim)

    def fresh():
        with torch.no_grad():
            return torch.tanh(agent.actor(obs)[0])

    calls = []
    real = HomBasis.assemble
    monkeypatch.setattr(HomBasis, "assemble", lambda self, c: calls.append(1) or real(self, c))
    fresh()
    per_forward = len(calls)
    calls.clear()
    a0 = agent.act(obs, deterministic=True)
    assert len(calls) == per_forward > 0
    assert torch.equal(agent.act(obs, deterministic=True), a0) and len(calls) == per_forward
    torch.testing.assert_close(a0, fresh(), rtol=0, atol=1e-6)
    calls.clear()
    agent.update(_batch(obs=sym.obs_dim, act=sym.action_dim))
    assert len(calls) == per_forward  # the actor loss's forward; the target reused the policy
    a1 = agent.act(obs, deterministic=True)
    assert not torch.equal(a1, a0)
    torch.testing.assert_close(a1, fresh(), rtol=0, atol=1e-6)
    torch.manual_seed(1)
    other = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    agent.actor.load_state_dict(other.actor.state_dict())
    torch.testing.assert_close(agent.act(obs, deterministic=True), fresh(), rtol=0, atol=1e-6)
    agent.double()
    assert agent.act(obs.double(), deterministic=True).dtype == torch.float64


def test_compiled_rpp_updates_match_eager_to_rounding():
    """``compile: true`` compiles every RPP-EMLP (actor, critics, targets) in place, keeps the state dict's
    keys, and its updates equal the eager ones up to float32 rounding; acting runs eagerly."""
    from rpp.experiments.mujoco_sac import acting

    sym = symmetries.get("Hopper-v5")
    agents = []
    for compile in (False, True):
        cfg = get("mujoco_sac").validate({"env": "Hopper-v5", "model": "rpp_policy_critic", "compile": compile})
        torch.manual_seed(0)
        agents.append(build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu"))
    eager, compiled = agents
    assert eager.state_dict().keys() == compiled.state_dict().keys()
    assert compiled.actor.net._compiled_call_impl is not None and eager.actor.net._compiled_call_impl is None
    assert all(q._compiled_call_impl is not None for q in (*compiled.critic.q, *compiled.critic_target.q))
    for k in range(3):
        batch = _batch(n=32, obs=sym.obs_dim, act=sym.action_dim, seed=k)
        for a in agents:
            a.update(batch)
    for (k, p), q in zip(eager.state_dict().items(), compiled.state_dict().values()):
        torch.testing.assert_close(q, p, rtol=1e-4, atol=1e-6, msg=k)
    obs = torch.randn(1, sym.obs_dim)
    with acting(cfg):
        torch.testing.assert_close(compiled.act(obs, deterministic=True), eager.act(obs, deterministic=True),
                                   rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Walker2d-v5"])
def test_emlp_policy_is_the_rpp_policy_without_its_free_path_and_stays_equivariant(tmp_path, env_id):
    """emlp_policy: the RPP actor's network with no free parameters (the same equivariant parameter
    shapes), its mean action equivariant to float32 rounding before and after SAC updates (where an
    RPP policy's is not), a free-path decay not read, and rpp_init: original refused at validation."""
    from rpp.experiments import PrintLogger
    from rpp.experiments.experiment import ValidationError
    from rpp.rl.networks import policy_equivariance_error

    exp = get("mujoco_sac")
    sym = symmetries.get(env_id)
    agents = {}
    for model in ("emlp_policy", "rpp_policy"):
        torch.manual_seed(0)
        agents[model] = build_agent(exp.validate({"env": env_id, "model": model}), sym, sym.obs_dim,
                                    sym.action_dim, "cpu")
    emlp, rpp = (dict(agents[m].actor.named_parameters()) for m in ("emlp_policy", "rpp_policy"))
    assert not any(n.endswith(("_basic",)) for n in emlp)
    assert {n: p.shape for n, p in rpp.items() if not n.endswith("_basic")} == {n: p.shape for n, p in emlp.items()}
    with torch.no_grad():  # the same equivariant prior, and the same function, on the same equivariant weights
        missing = agents["rpp_policy"].actor.load_state_dict(agents["emlp_policy"].actor.state_dict(), strict=False)
        assert not missing.unexpected_keys and all(k.endswith("_basic") for k in missing.missing_keys)
        agents["rpp_policy"].actor.net.zero_free_()
        assert float(agents["emlp_policy"].actor.prior_penalty()) == pytest.approx(
            float(agents["rpp_policy"].actor.prior_penalty()))
        x = torch.randn(8, sym.obs_dim)
        torch.testing.assert_close(agents["emlp_policy"].actor(x)[0], agents["rpp_policy"].actor(x)[0])
    rng = np.random.default_rng(0)
    batch = {"obs": torch.as_tensor(rng.normal(size=(64, sym.obs_dim)), dtype=torch.float32),
             "action": torch.as_tensor(rng.uniform(-1, 1, size=(64, sym.action_dim)), dtype=torch.float32),
             "reward": torch.as_tensor(rng.normal(size=64), dtype=torch.float32),
             "terminated": torch.zeros(64), "episode_end": torch.zeros(64)}
    batch["next_obs"] = batch["obs"] + 0.01
    states = rng.normal(size=(128, sym.obs_dim))
    for model, agent in agents.items():
        for _ in range(3):
            agent.update(batch)
        err = policy_equivariance_error(agent.actor, sym, states)
        assert (err < 1e-5) if model == "emlp_policy" else (err > 1e-3), (model, err)
    assert (exp.identity(exp.validate({"env": env_id, "model": "emlp_policy"}))
            != exp.identity(exp.validate({"env": env_id, "model": "rpp_policy"})))
    with pytest.raises(ValidationError, match="needs a free path"):
        exp.validate({"env": env_id, "model": "emlp_policy", "rpp_init": "original"})
    small = {"env": env_id, "model": "emlp_policy", "hidden": [16, 16], "batch_size": 8, "total_steps": 40,
             "start_steps": 20, "eval_every": 40, "eval_episodes": 1, "log_every": 20, "checkpoint_every": 0}
    summary = exp.run(exp.validate(small), PrintLogger(tmp_path / "checkpoint", every=10**9))
    assert summary["steps"] == 40 and math.isfinite(summary["final_return"])


def test_emlp_policy_critic_has_invariant_critics_without_free_paths(tmp_path):
    """emlp_policy_critic: the RPP policy + critic without free paths. Its critics are the RPP critics'
    equivariant networks (same parameter shapes, no free ones), each Q invariant, Q(T s, A a) = Q(s, a),
    before and after SAC updates (where an RPP critic's is not), the critics' free-path decay not read,
    rpp_init: original refused; a short run finishes."""
    from rpp.experiments import PrintLogger
    from rpp.experiments.experiment import ValidationError

    exp = get("mujoco_sac")
    sym = symmetries.get("Walker2d-v5")
    agents = {}
    for model in ("emlp_policy_critic", "rpp_policy_critic"):
        torch.manual_seed(0)
        cfg = exp.validate({"env": "Walker2d-v5", "model": model, "critic_basic_wd": 1e-3})
        agents[model] = build_agent(cfg, sym, sym.obs_dim, sym.action_dim, "cpu")
    emlp, rpp = (dict(agents[m].critic.named_parameters()) for m in ("emlp_policy_critic", "rpp_policy_critic"))
    assert emlp and not any(n.endswith("_basic") for n in emlp)
    assert any(n.endswith("_basic") for n in rpp)
    assert {n: p.shape for n, p in rpp.items() if not n.endswith("_basic")} == {n: p.shape for n, p in emlp.items()}
    assert not any(n.endswith("_basic") for n, _ in agents["emlp_policy_critic"].actor.named_parameters())
    assert float(agents["emlp_policy_critic"].critic.prior_penalty()) == 0.0  # no decay on either path

    batch = _batch(obs=sym.obs_dim, act=sym.action_dim)
    rng = np.random.default_rng(0)
    s = rng.normal(size=(32, sym.obs_dim))
    a = rng.uniform(-1, 1, size=(32, sym.action_dim))
    g = sym.check_elements()[0][1]  # the leg swap

    def invariance_error(critic):
        with torch.no_grad():
            q, q_moved = (critic(torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(u, dtype=torch.float32))
                          for x, u in ((s, a), (sym.transform_obs(s, g), sym.transform_actions(a, g))))
            return float((q_moved - q).abs().max() / q.abs().max())

    assert invariance_error(agents["emlp_policy_critic"].critic) < 1e-5
    for model, agent in agents.items():
        for _ in range(3):
            agent.update(batch)
        err = invariance_error(agent.critic)
        assert (err < 1e-5) if model == "emlp_policy_critic" else (err > 1e-4), (model, err)
    with pytest.raises(ValidationError, match="needs a free path"):
        exp.validate({"env": "Walker2d-v5", "model": "emlp_policy_critic", "rpp_init": "original"})
    small = {"env": "Walker2d-v5", "model": "emlp_policy_critic", "hidden": [16, 16], "batch_size": 8,
             "total_steps": 40, "start_steps": 20, "eval_every": 40, "eval_episodes": 1, "log_every": 20,
             "checkpoint_every": 0}
    summary = exp.run(exp.validate(small), PrintLogger(tmp_path / "checkpoint", every=10**9))
    assert summary["steps"] == 40 and math.isfinite(summary["final_return"])
