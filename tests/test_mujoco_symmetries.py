"""The MuJoCo state representations of tests/zoo.py against the simulator itself.

``zoo.MUJOCO`` holds the library's verified reps (``rpp.rl.symmetries``). This file checks them with a
one-step check written independently of ``rpp.rl.symcheck``: for a group generator g with state
action rho_in(g) and action action rho_out(g), step(rho_in s, rho_out a) must equal rho_in step(s, a)
when the symmetry is real. The state is the full (unclipped) observation layout ``qpos[k:], qvel``
(``k`` root coordinates the dynamics do not depend on), put in the rep's layout by the library's
``state_index`` (a permutation for every env but Humanoid, whose root quaternion becomes a matrix;
the Humanoid's root algebra is checked without the simulator below, and with it in
tests/test_rl_symmetries.py).
"""

import numpy as np
import pytest
import torch

from rpp.rl import symmetries
from zoo import MUJOCO

gym = pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")



def _rho(rep, g):
    return torch.as_tensor(rep.rho(g), dtype=torch.float64).numpy()


def one_step_errors(name: str, generator: int, samples: int = 6, seed: int = 0) -> list[float]:
    sym = symmetries.get(f"{name}-v5", "verified")
    assert sym.root != "matrix"
    G, rep_in, rep_out = MUJOCO[name]
    g = G.discrete_generators[generator]
    order, act_order = sym.state_index, sym.action_index
    r_in, r_out = _rho(rep_in, g), _rho(rep_out, g)
    env = gym.make(sym.env_id, **sym.env_kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    sim = env.unwrapped
    k = sym.excluded_qpos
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


def test_zoo_mujoco_reps_are_the_library_verified_reps():
    assert sorted(MUJOCO) == sorted(e.split("-")[0] for e in symmetries.ENVS)
    for env_id in symmetries.ENVS:
        sym = symmetries.get(env_id, "verified")
        G, rin, rout = MUJOCO[env_id.split("-")[0]]
        assert G is sym.group and rin is sym.state_rep and rout is sym.action_rep
        assert rin(G) is rin and rin.G == G  # bound: binding again to the same group is a no-op


@pytest.mark.parametrize("name", ["Walker2d", "Swimmer", "Ant"])
def test_exact_symmetries_commute_with_one_step(name):
    """Walker2d's leg swap, Swimmer's y-mirror and Ant's 90-degree rotation are symmetries of the
    v5 dynamics: one step commutes with them to round-off."""
    assert max(one_step_errors(name, 0)) < 1e-10


@pytest.mark.parametrize("name", ["Hopper", "HalfCheetah"])
def test_soft_symmetries_do_not(name):
    """Hopper's and HalfCheetah's front/back mirrors are the paper's *soft* symmetries: far from
    commuting with the dynamics (what RPP is for)."""
    assert np.median(one_step_errors(name, 0)) > 0.05


def test_humanoid_root_matrix_rotates_from_the_left_and_mirrors_on_both_sides():
    """A world rotation Rz maps the body-to-world matrix M to Rz M (not Rz M Rz^T): rho = Rz (x) I on the
    nine row-major entries, the world velocity rotates, the body angular velocity does not. The mirror
    F = diag(1, -1, 1) maps M to F M F and the body angular velocity w to -F w (a pseudovector)."""
    G, rep_in, _ = MUJOCO["Humanoid"]
    M = torch.linalg.qr(torch.randn(3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0)))[0]
    M = M * torch.sign(torch.linalg.det(M))
    s = torch.zeros(50, dtype=torch.float64)
    s[1:10] = M.reshape(-1)
    s[27:30] = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    s[30:33] = torch.tensor([4.0, 5.0, 6.0], dtype=torch.float64)
    th = 0.7
    g = torch.linalg.matrix_exp(th * G.lie_algebra[0])
    Rz = g[:3, :3]
    assert torch.allclose(Rz[:2, :2], torch.tensor([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]],
                                                   dtype=torch.float64))
    out = rep_in.rho(g) @ s
    torch.testing.assert_close(out[1:10].reshape(3, 3), Rz @ M)
    torch.testing.assert_close(out[27:30], Rz @ s[27:30])
    torch.testing.assert_close(out[30:33], s[30:33])
    F = torch.diag(torch.tensor([1.0, -1.0, 1.0], dtype=torch.float64))
    out = rep_in.rho(G.discrete_generators[0]) @ s
    torch.testing.assert_close(out[1:10].reshape(3, 3), F @ M @ F)
    torch.testing.assert_close(out[27:30], F @ s[27:30])
    torch.testing.assert_close(out[30:33], -F @ s[30:33])
