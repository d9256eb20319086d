"""The MuJoCo state representations of tests/zoo.py against the simulator itself.

One-step check, as in /work/shared/notes/mujoco.md: for a group generator g with state action
rho_in(g) and action action rho_out(g), step(rho_in s, rho_out a) must equal rho_in step(s, a) when the
symmetry is real. The state is the full (unclipped) observation layout ``qpos[k:], qvel`` (``k`` root
coordinates the dynamics do not depend on), which is what the v5 observations hold.
"""

import numpy as np
import pytest
import torch

from zoo import MUJOCO, MUJOCO_OBS_ORDER

gym = pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

# env id, make() kwargs, root coordinates left out of the state, action order of the rep's layout
ENVS = {
    "Hopper": ("Hopper-v5", {}, 1, [0, 1, 2]),
    "HalfCheetah": ("HalfCheetah-v5", {}, 1, list(range(6))),
    "Walker2d": ("Walker2d-v5", {}, 1, [0, 3, 1, 4, 2, 5]),
    "Swimmer": ("Swimmer-v5", {}, 2, [0, 1]),
    "Ant": ("Ant-v5", {"include_cfrc_ext_in_observation": False}, 2, [2, 4, 6, 0, 3, 5, 7, 1]),
}


def _rho(rep, g):
    return torch.as_tensor(rep.rho(g), dtype=torch.float64).numpy()


def one_step_errors(name: str, generator: int, samples: int = 6, seed: int = 0) -> list[float]:
    env_id, kwargs, k, act_order = ENVS[name]
    G, rep_in, rep_out = MUJOCO[name]
    g = G.discrete_generators[generator]
    order = np.asarray(MUJOCO_OBS_ORDER[name])
    r_in, r_out = _rho(rep_in, g), _rho(rep_out, g)
    env = gym.make(env_id, **kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    sim = env.unwrapped
    nq = sim.data.qpos.size

    def transform(s):
        out = np.empty_like(s)
        out[order] = r_in @ s[order]
        return out

    def act(a):
        out = np.empty_like(a)
        out[act_order] = r_out @ a[act_order]
        return out

    def step_from(root, s, a):
        sim.set_state(np.concatenate([root, s[:nq - k]]), s[nq - k:])
        env.step(a)
        return np.concatenate([sim.data.qpos[k:], sim.data.qvel])

    errors = []
    for i in range(samples):
        for _ in range(20):  # walk to a reachable state
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset(seed=seed + i + 1)
        root = sim.data.qpos[:k].copy()
        s = np.concatenate([sim.data.qpos[k:], sim.data.qvel])
        a = env.action_space.sample()
        s1 = step_from(root, s, a)
        s2 = step_from(root, transform(s), act(a))
        errors.append(float(np.linalg.norm(s2 - transform(s1)) / max(np.linalg.norm(s1), 1e-12)))
        sim.set_state(np.concatenate([root, s1[:nq - k]]), s1[nq - k:])
    env.close()
    return errors


@pytest.fixture(autouse=True)
def _scratch_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # mujoco writes MUJOCO_LOG.TXT into the working directory


@pytest.mark.parametrize("name,generator", [("Walker2d", 0), ("Swimmer", 0), ("Ant", 0)])
def test_exact_symmetries_commute_with_one_step(name, generator):
    """Walker2d's leg swap, Swimmer's y-mirror and Ant's 90-degree rotation are symmetries of the
    v5 dynamics: one step commutes with them to round-off."""
    assert max(one_step_errors(name, generator)) < 1e-6


@pytest.mark.parametrize("name,generator", [("Hopper", 0), ("HalfCheetah", 0), ("Swimmer", 1)])
def test_soft_symmetries_do_not(name, generator):
    """Hopper's and HalfCheetah's front/back mirrors and Swimmer's front/back joint swap are the
    paper's *soft* symmetries: far from commuting with the dynamics (what RPP is for)."""
    assert np.median(one_step_errors(name, generator)) > 1e-3


def test_humanoid_rotation_acts_on_the_root_matrix_from_the_left():
    """A world rotation Rz maps the body-to-world matrix M to Rz M (not Rz M Rz^T): in row-major
    order, rho = Rz (x) I on the nine matrix entries, and the world velocity rotates with Rz."""
    G, rep_in, _ = MUJOCO["Humanoid"]
    g = torch.as_tensor(G.samples(1, generator=0)[0], dtype=torch.float64)
    rho = torch.as_tensor(rep_in.rho(g), dtype=torch.float64)
    M = torch.linalg.qr(torch.randn(3, 3, dtype=torch.float64))[0]
    s = torch.zeros(50, dtype=torch.float64)
    s[1:10] = M.reshape(-1)
    s[27:30] = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    out = rho @ s
    torch.testing.assert_close(out[1:10].reshape(3, 3), g @ M)
    torch.testing.assert_close(out[27:30], g @ s[27:30])
