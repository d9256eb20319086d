"""The MuJoCo transition-model experiment: its data split, its models' symmetry, a run, its grids."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

from rpp.experiments import PrintLogger, get  # noqa: E402
from rpp.experiments.mujoco_transition import DeltaModel, build_net, split, trajectories, windows  # noqa: E402
from rpp.rl import symmetries  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def buffer(tmp_path_factory):
    """4,000 transitions of Hopper-v5 under small random actions, saved as SAC's replay buffer is."""
    import gymnasium as gym

    from rpp.rl.replay import ReplayBuffer

    sym = symmetries.get("Hopper-v5")
    env = gym.make("Hopper-v5", **sym.env_kwargs)
    obs, _ = env.reset(seed=0)
    buf = ReplayBuffer(env.observation_space.shape[0], env.action_space.shape[0], 4000)
    rng = np.random.default_rng(0)
    for _ in range(4000):
        a = rng.uniform(-0.3, 0.3, 3)
        nxt, r, term, trunc, _ = env.step(a)
        buf.add(obs, a, r, nxt, term, term or trunc)
        obs = nxt if not (term or trunc) else env.reset()[0]
    path = tmp_path_factory.mktemp("buf") / "replay_buffer.npz"
    buf.save(path)
    return path


def test_split_keeps_chunks_inside_episodes_and_away_from_the_held_out_ones(buffer):
    from rpp.rl.replay import load_transitions

    arrays = load_transitions(buffer)
    eps = trajectories(arrays)
    assert sum(b - a for a, b in eps) == 4000
    for a, b in eps:  # within an episode the next state is the following observation
        np.testing.assert_array_equal(arrays["next_obs"][a:b - 1], arrays["obs"][a + 1:b])
    chunks, held = split(arrays, 300, 10, 5, 60, seed=3)
    episode_of = np.zeros(4000, dtype=int)
    for i, (a, b) in enumerate(eps):
        episode_of[a:b] = i
    held_eps = set(episode_of[held])
    assert len(held_eps) == 5 and all(eps[e][1] - eps[e][0] >= 60 and eps[e][0] == s for e, s in zip(sorted(held_eps), held))
    assert len(set(chunks)) == 300
    for s in chunks:  # a chunk stays in one episode, and not a held-out one
        assert episode_of[s] == episode_of[s + 9] and episode_of[s] not in held_eps
    again, held2 = split(arrays, 300, 10, 5, 60, seed=3)
    np.testing.assert_array_equal(chunks, again) and np.testing.assert_array_equal(held, held2)
    with pytest.raises(ValueError, match="episodes of at least 1000"):
        split(arrays, 10, 10, 5, 1000, seed=0)


@pytest.mark.parametrize("env,variant", [("Hopper-v5", "verified"), ("Walker2d-v5", "verified"),
                                         ("Swimmer-v5", "paper")])
def test_rpp_model_without_its_free_path_is_equivariant(env, variant):
    """The RPP dynamics model maps state_rep + action_rep to state_rep: with the free path at zero,
    one predicted step commutes with the group."""
    import torch

    from rpp.nn import equivariance_error

    sym = symmetries.get(env, variant)
    net = build_net({"model": "rpp", "num_layers": 2, "equiv_prior_var": 1e6, "basic_prior_var": 3.0}, sym, "cpu")
    net.double().zero_free_()
    xu = torch.randn(64, sym.state_dim + sym.action_dim, dtype=torch.float64)
    assert equivariance_error(net, sym.state_rep + sym.action_rep, sym.state_rep, sym.group, xu) < 1e-9
    model = DeltaModel(net)
    out = model.rollout(xu[:, :sym.state_dim], xu[:, None, sym.state_dim:].expand(-1, 3, -1))
    assert out.shape == (64, 4, sym.state_dim)


def test_a_run_logs_every_horizon(buffer, tmp_path):
    from rpp.experiments import Logger

    seen: list[dict] = []

    class Capture(Logger):
        def _record(self, step, scalars):
            seen.append(dict(scalars))

    exp = get("mujoco_transition")
    cfg = exp.validate({"model": "rpp", "replay_buffer": str(buffer), "n_chunks": 100, "chunk_len": 5,
                        "n_heldout": 3, "heldout_len": 30, "horizons": [1, 10, 25, 50], "epochs": 2,
                        "eval_every": 1, "checkpoint_every": 0, "batch_size": 50})
    out = exp.run(cfg, Capture(tmp_path))
    assert set(out) >= {"rollout_err_h1", "rollout_err_h10", "rollout_err_h25", "epoch_s"}
    assert "rollout_err_h50" not in out  # beyond the held-out length
    assert all(np.isfinite(out[k]) and out[k] > 0 for k in out if k.startswith("rollout_err"))
    evals = [s for s in seen if "rollout_err_h1" in s]
    assert len(evals) == 2 and all("free_fraction_L0" in s for s in evals)
    assert any("train_l1" in s for s in seen)


def test_transition_grids_need_the_sac_baseline():
    from jobs.grid import load_specs

    specs = load_specs(ROOT / "grids/paper/mujoco_transition.yaml")
    assert len(specs) == 6 * 3 * 4  # mlp, rpp verified, rpp paper
    assert all(s.needs[0].grid == "mujoco_sac" and s.needs[0].match["model"] == "mlp" for s in specs)
    smoke = load_specs(ROOT / "grids/smoke/mujoco_transition.yaml")
    assert {s.needs[0].grid for s in smoke} == {"mujoco_sac_smoke"}


def test_a_diverged_rollout_counts_as_a_large_error_not_nan():
    import torch

    from rpp.experiments.mujoco_transition import DIVERGED, rollout_metrics

    target = torch.zeros(4, 11, 3)
    pred = torch.zeros(4, 11, 3)
    pred[0, 5:] = float("inf")
    pred[1, 8:] = float("nan")
    pred[2, :, 0] = 3.0  # off by 1 in the mean over features
    m = rollout_metrics(pred, target, [1, 5, 10])
    assert m["rollout_err_h1"] == pytest.approx(0.25) and m["rollout_diverged_h1"] == 0
    assert m["rollout_err_h5"] == pytest.approx((DIVERGED + 1) / 4) and m["rollout_diverged_h5"] == 0.25
    assert m["rollout_err_h10"] == pytest.approx((2 * DIVERGED + 1) / 4) and m["rollout_diverged_h10"] == 0.5
    # the median over the 4 trajectories' errors: (0, 0, 0, 1) at step 1, (0, 0, 1, DIVERGED) at 5,
    # (0, 1, DIVERGED, DIVERGED) once two have diverged
    assert m["rollout_median_h1"] == pytest.approx(0.0) and m["rollout_median_h5"] == pytest.approx(0.5)
    assert m["rollout_median_h10"] == pytest.approx((1 + DIVERGED) / 2)
