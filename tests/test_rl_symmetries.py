"""rpp.rl.symmetries (the MuJoCo symmetry library) and rpp.rl.symcheck (its simulator check).

The one-step numbers pinned here are measured with ``symcheck.check(env, variant, samples=30, seed=0)``
(gymnasium 1.4.0, mujoco 4.0.1); ``python -m rpp.rl.symcheck ENV --variant V`` prints the same table.
"""
from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from rpp.groups import Z
from rpp.reps import Rep
from rpp.rl import symmetries
from rpp.rl.symmetries import ENVS, VARIANTS

ROOT = Path(__file__).resolve().parents[1]
ALL = [(e, v) for e in ENVS for v in VARIANTS]
ACTION_DIMS = {"Hopper-v5": 3, "HalfCheetah-v5": 6, "Walker2d-v5": 6, "Swimmer-v5": 2, "Ant-v5": 8, "Humanoid-v5": 17}
STATE_DIMS = {"Hopper-v5": 11, "HalfCheetah-v5": 17, "Walker2d-v5": 17, "Swimmer-v5": 8, "Ant-v5": 27, "Humanoid-v5": 50}


def _sim():
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("mujoco")
    return gym


@pytest.fixture(autouse=True)
def _scratch_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # mujoco writes MUJOCO_LOG.TXT into the working directory


@functools.lru_cache(maxsize=None)
def _check(env_id: str, variant: str, cone: str | None = None) -> dict:
    from rpp.rl import symcheck
    return {r["generator"]: r for r in symcheck.check(env_id, variant, samples=30, seed=0, cone=cone)}


# ---- API -------------------------------------------------------------------------------------------
def test_api_surface():
    assert ENVS == ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Swimmer-v5", "Ant-v5", "Humanoid-v5")
    assert VARIANTS == ("verified", "paper")
    from rpp import rl
    assert rl.get is symmetries.get and rl.ENVS is ENVS
    for env_id, variant in ALL:
        sym = symmetries.get(env_id, variant=variant)
        assert (sym.env_id, sym.variant) == (env_id, variant)
        assert sym is symmetries.get(env_id.split("-")[0].lower(), variant)  # cached; short names work
        assert sym.state_dim == sym.state_rep.size() == STATE_DIMS[env_id]
        assert sym.action_dim == sym.action_rep.size() == ACTION_DIMS[env_id]
        assert sym.middle_rep.size() == 256 and sym.action_std_rep.size() == sym.action_dim
        for rep in (sym.state_rep, sym.action_rep, sym.middle_rep, sym.action_std_rep):
            assert isinstance(rep, Rep) and rep.G == sym.group
        assert sorted(sym.state_index.tolist()) == list(range(len(sym.state_index)))
        assert "State features" in sym.layout_table() and sym.env_id in repr(sym)
    assert symmetries.get("Ant-v5").env_kwargs == {"include_cfrc_ext_in_observation": False}
    assert symmetries.get("Humanoid-v5", "paper").env_kwargs == {
        f"include_{k}_in_observation": False for k in ("cinert", "cvel", "qfrc_actuator", "cfrc_ext")}
    assert symmetries.get("Walker2d-v5").env_kwargs == {}
    with pytest.raises(ValueError, match="unknown env"):
        symmetries.get("Walker2d-v3")
    with pytest.raises(ValueError, match="unknown variant"):
        symmetries.get("Walker2d-v5", "exact")
    for fn in (symmetries.hopper, symmetries.half_cheetah, symmetries.walker2d, symmetries.swimmer,
               symmetries.ant, symmetries.humanoid):
        assert "State features (" in fn.__doc__ and "Actions (rep layout" in fn.__doc__
    assert "=====" in symmetries.__doc__


def test_env_kwargs_give_the_assumed_dims():
    gym = _sim()
    for env_id in ENVS:
        sym = symmetries.get(env_id)
        env = gym.make(env_id, **sym.env_kwargs)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (sym.obs_dim,) and env.action_space.shape == (sym.action_dim,)
        assert env.unwrapped.model.nq - sym.excluded_qpos + env.unwrapped.model.nv == sym.obs_dim
        env.close()
        full, _ = gym.make(env_id).reset(seed=0)
        assert full.shape == (sym.full_obs_dim,)
        np.testing.assert_allclose(sym.features(full), sym.features(obs))
        original, _ = gym.make(env_id, **sym.original_kwargs).reset(seed=0)  # what the original's MLPs saw
        assert original.shape == (sym.original_obs_dim,)
        np.testing.assert_allclose(sym.features(original), sym.features(obs))
        np.testing.assert_array_equal(original[:sym.obs_dim], obs)
    # only Humanoid's MLPs saw more than the RPP networks' state: cinert, cvel, qfrc_actuator (v2's contact
    # forces were zero, as Ant's were)
    assert {e: symmetries.get(e).original_obs_dim for e in ENVS if symmetries.get(e).original_kwargs
            != symmetries.get(e).env_kwargs} == {"Humanoid-v5": 270}
    with pytest.raises(ValueError, match="270"):
        symmetries.get("Humanoid-v5").features(np.zeros(100))


# ---- representations ---------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id,variant", ALL)
def test_reps_are_orthogonal_representations(env_id, variant):
    sym = symmetries.get(env_id, variant)
    G = sym.group
    gs = G.samples(6, generator=0)
    hs = G.samples(6, generator=1)
    gens = G.discrete_generators
    for rep in (sym.state_rep, sym.action_rep, sym.middle_rep, sym.action_std_rep):
        R, Rh, Rgh = rep.rho(gs), rep.rho(hs), rep.rho(gs @ hs)
        eye = torch.eye(rep.size(), dtype=torch.float64)
        assert torch.allclose(R @ R.transpose(1, 2), eye.expand_as(R), atol=1e-10)  # orthogonal
        assert torch.allclose(Rgh, R @ Rh, atol=1e-10)                              # homomorphism
        assert torch.allclose(rep.rho(torch.eye(G.d, dtype=torch.float64)), eye)
        for g in gens:  # generator orders: g^2 = 1 for the mirrors / swaps, g^4 = 1 for Z4
            n = 4 if env_id == "Ant-v5" else 2
            assert torch.allclose(torch.linalg.matrix_power(rep.rho(g), n), eye, atol=1e-12)
    # the state and action reps are not trivial: every group generator moves them
    for g in gens:
        assert not torch.allclose(sym.state_rep.rho(g), torch.eye(sym.state_dim, dtype=torch.float64))
        assert not torch.allclose(sym.action_rep.rho(g), torch.eye(sym.action_dim, dtype=torch.float64))
    # log-std rep = |action rep|: a std never changes sign
    for g in list(gens) + [gs[0]]:
        A, Sd = sym.action_rep.rho(g), sym.action_std_rep.rho(g)
        if variant == "paper" and env_id == "Humanoid-v5":
            assert torch.equal(Sd, A)  # the original: action_std_rep defaults to action_rep, signs included
        else:
            assert torch.allclose(Sd, A.abs(), atol=1e-12)


@pytest.mark.parametrize("env_id,variant", ALL)
def test_middle_rep_builds_equivariant_networks(env_id, variant):
    """The hidden rep and the log-std rep are usable: EMLP state -> actions / log-stds with middle_rep
    hidden layers is equivariant (and not identically zero)."""
    from rpp.nn import EMLP, equivariance_error
    sym = symmetries.get(env_id, variant)
    torch.manual_seed(0)
    x = torch.randn(8, sym.state_dim, dtype=torch.float64)
    for out in (sym.action_rep, sym.action_std_rep):
        m = EMLP(sym.state_rep, out, sym.group, ch=sym.middle_rep, num_layers=2, dtype=torch.float64)
        with torch.no_grad():
            assert m(x).abs().max() > 1e-8
            assert equivariance_error(m, sym.state_rep, out, sym.group, x) < 1e-10


def test_paper_variant_is_the_original_code():
    """Literal facts of mfinzi/residual-pathway-priors RL/representations.py."""
    diag = lambda env: torch.diagonal(symmetries.get(env, "paper").state_rep.rho(Z(2).discrete_generators[0]))  # noqa: E731
    assert diag("Hopper-v5").tolist() == [1, -1, -1, -1, -1, -1, 1, -1, -1, -1, -1]            # T(0)+4P+(P+T(0))+4P
    assert diag("HalfCheetah-v5").tolist() == [1] + 8 * [-1] + [1] + 7 * [-1]                   # T(0)+8P+T(0)+7P
    assert diag("Swimmer-v5").tolist() == [-1, -1, -1, 1, 1, -1, -1, -1]                       # vy invariant
    assert symmetries.get("Swimmer-v5").state_rep.rho(Z(2).discrete_generators[0])[4, 4] == -1  # verified: vy flips
    w = symmetries.get("Walker2d-v5", "paper")
    assert w.state_index.tolist() == [0, 1, 2, 5, 3, 6, 4, 7, 8, 9, 10, 11, 14, 12, 15, 13, 16]  # walker_perm
    assert w.action_index.tolist() == [0, 3, 1, 4, 2, 5]                                         # walker_action_perm
    a = symmetries.get("Ant-v5", "paper")
    assert a.group == Z(4)
    assert a.state_index.tolist() == [0, 1, 2, 3, 4, 5, 7, 9, 11, 6, 8, 10, 12, 13, 14, 15, 16, 17, 18,
                                      19, 21, 23, 25, 20, 22, 24, 26]                            # ant_state_perm
    assert a.action_index.tolist() == [0, 2, 4, 6, 1, 3, 5, 7]                                   # ant_action_perm
    g4 = Z(4).discrete_generators[0]
    assert torch.equal(a.state_rep.rho(g4)[:5, :5], torch.eye(5, dtype=torch.float64))          # root untouched
    h = symmetries.get("Humanoid-v5", "paper")
    perm = np.arange(50)  # _humanoid_state_perm2 applied to arange(50)
    lap = np.array([0, 4, 1, 5, 2, 6, 3, 7, 8, 11, 9, 12, 10, 13])
    perm = np.concatenate([perm[:13], perm[13:27][lap], perm[27:36], perm[36:][lap]])
    assert h.state_index.tolist() == perm.tolist()
    assert h.action_index.tolist() == [0, 1, 2] + (3 + lap).tolist()
    F = torch.tensor([[0.0, 1, 0], [1, 0, 0], [0, 0, 1]], dtype=torch.float64)  # vector3 = T(1)+T(0) of Z(2)
    torch.testing.assert_close(h.state_rep.rho(Z(2).discrete_generators[0])[1:10, 1:10], torch.kron(F, F))
    sizes = {e: [(repr(a), n) for a, n in _counts(symmetries.get(e, "paper").middle_rep)] for e in ENVS}
    assert sizes["Hopper-v5"] == sizes["HalfCheetah-v5"] == sizes["Swimmer-v5"] == [("Scalar", 126), ("V", 55),
                                                                                      ("V^2", 5)]
    assert sizes["Walker2d-v5"] == sizes["Humanoid-v5"] == [("Scalar", 136), ("V", 60)]
    assert sizes["Ant-v5"] == [("Scalar", 136), ("V", 30)]


def _counts(rep):
    out: dict = {}
    for a, _ in rep._layout()[0]:
        out[a] = out.get(a, 0) + 1
    return list(out.items())


# ---- features and actions --------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENVS)
def test_features_numpy_and_torch_batches(env_id):
    gym = _sim()
    sym = symmetries.get(env_id)
    env = gym.make(env_id, **sym.env_kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    obs = []
    for _ in range(12):
        o, *_ = env.step(env.action_space.sample())
        obs.append(o)
    env.close()
    X = np.stack(obs).reshape(3, 4, -1).astype(np.float64)
    f = sym.features(X)
    assert isinstance(f, np.ndarray) and f.shape == (3, 4, sym.state_dim)
    ft = sym.features(torch.as_tensor(X))
    assert isinstance(ft, torch.Tensor) and ft.dtype == torch.float64
    np.testing.assert_allclose(ft.numpy(), f, atol=1e-12)
    np.testing.assert_allclose(sym.features(X[1, 2]), f[1, 2], atol=1e-12)
    assert sym.features(X.astype(np.float32)).dtype == np.float32
    back = sym.obs_from_features(f)
    if sym.root == "matrix":  # q and -q are the same orientation: the inverse returns w >= 0
        back[..., 1:5] *= np.sign(back[..., 1:2] * X[..., 1:2])
        M = f[..., 1:10].reshape(3, 4, 3, 3)
        np.testing.assert_allclose(M @ np.swapaxes(M, -1, -2), np.broadcast_to(np.eye(3), M.shape), atol=1e-6)
        np.testing.assert_allclose(np.linalg.det(M), 1.0, atol=1e-6)
    np.testing.assert_allclose(back, X, atol=1e-6)
    with pytest.raises(ValueError):
        sym.features(X[..., :-1])
    a = np.random.default_rng(0).normal(size=(5, sym.action_dim))
    np.testing.assert_array_equal(sym.actions_to_env(sym.actions_from_env(a)), a)
    at = torch.as_tensor(a)
    assert torch.equal(sym.actions_from_env(at), torch.as_tensor(sym.actions_from_env(a)))
    assert torch.equal(sym.actions_to_env(at), torch.as_tensor(sym.actions_to_env(a)))


def test_quaternion_matrix_map_is_the_mujoco_one():
    mujoco = pytest.importorskip("mujoco")
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    for qi, Mi in zip(q, symmetries.quat_to_matrix(q)):
        ref = np.zeros(9)
        mujoco.mju_quat2Mat(ref, qi)
        np.testing.assert_allclose(Mi, ref, atol=1e-12)
    back = symmetries.matrix_to_quat(symmetries.quat_to_matrix(q))
    np.testing.assert_allclose(back * np.sign(back[:, :1] * q[:, :1]), q, atol=1e-12)
    np.testing.assert_allclose(symmetries.quat_to_matrix(torch.as_tensor(q)).numpy(), symmetries.quat_to_matrix(q))


# ---- the simulator: one step -------------------------------------------------------------------------
@pytest.mark.parametrize("env_id,variant", [("Walker2d-v5", "verified"), ("Walker2d-v5", "paper"),
                                            ("Swimmer-v5", "verified"), ("Ant-v5", "verified")])
def test_exact_symmetries_are_exact(env_id, variant):
    _sim()
    rows = _check(env_id, variant)
    for r in rows.values():
        assert r["exact"] is True
        assert r["median"] <= 1e-10 and r["max"] <= 1e-10, r
        assert r["features"] <= 1e-12


def test_humanoid_verified_is_nearly_exact():
    """Rotations: exact except at contacts, where MuJoCo's default pyramidal friction cone has world-
    aligned edges (measured max 1.4e-2 over 30 states; median ~1e-15: most sampled states are not in
    contact); exact with the elliptic cone. The mirror: median 6.9e-3, max 1.8e-2 (the model's left and
    right differ: right_hip_y armature, left_knee stiffness), ~3e-7 once those two are equalised."""
    _sim()
    rows = _check("Humanoid-v5", "verified")
    rot = [r for name, r in rows.items() if name.startswith("rot_z")]
    assert len(rot) == 3
    assert max(r["max"] for r in rot) < 0.05 and max(r["median"] for r in rot) < 1e-6
    assert max(r["max"] for r in rot) > 1e-4  # the pyramidal cone is not rotation invariant
    assert all(r["features"] < 1e-12 for r in rows.values())
    m = rows["mirror_y"]
    assert 1e-3 < m["median"] < 0.02 and m["max"] < 0.05
    ell = _check("Humanoid-v5", "verified", cone="elliptic")
    assert max(r["max"] for name, r in ell.items() if name.startswith("rot_z")) < 1e-10
    # equalise the two left/right differences of the model: the mirror becomes (nearly) exact
    from rpp.rl import symcheck
    sym = symmetries.get("Humanoid-v5")
    env = symcheck.make_env(sym)
    mdl = env.unwrapped.model
    mdl.dof_armature[mdl.joint("right_hip_y").dofadr[0]] = mdl.dof_armature[mdl.joint("left_hip_y").dofadr[0]]
    mdl.jnt_stiffness[mdl.joint("left_knee").id] = mdl.jnt_stiffness[mdl.joint("right_knee").id]
    e, _ = symcheck.one_step_errors(sym, sym.group.discrete_generators[0], symcheck.sample_states(env, sym, 10), env)
    env.close()
    assert np.median(e) < 1e-5


@pytest.mark.parametrize("env_id,variant,lo", [
    ("Hopper-v5", "verified", 0.5), ("Hopper-v5", "paper", 0.5),            # measured median 0.84
    ("HalfCheetah-v5", "verified", 0.1), ("HalfCheetah-v5", "paper", 0.1),  # 0.26
    ("Swimmer-v5", "paper", 0.05),                                          # 0.17: vy treated as invariant
    ("Ant-v5", "paper", 1.0),                                               # 3.0: legs permuted, root not
    ("Humanoid-v5", "paper", 0.3),                                          # 0.61: x<->y swap, wrong signs
])
def test_soft_and_wrong_symmetries_are_measurably_not_exact(env_id, variant, lo):
    _sim()
    for r in _check(env_id, variant).values():
        assert r["exact"] is False
        assert r["median"] > lo, r


# ---- the CLI -----------------------------------------------------------------------------------------
def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "rpp.rl.symcheck", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"})


def test_symcheck_cli(tmp_path):
    _sim()
    p = _cli("Swimmer-v5", "--samples", "3", "--seed", "1", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith("Swimmer-v5 verified mirror_y: one-step median ")
    med = float(lines[0].split("median ")[1].split()[0])
    assert med < 1e-10
    bad = _cli("Walker3d", cwd=tmp_path)
    assert bad.returncode == 2 and bad.stdout == ""
    assert len(bad.stderr.strip().splitlines()) == 1 and "unknown env 'Walker3d'" in bad.stderr
    h = _cli("--help", cwd=tmp_path)
    assert h.returncode == 0 and "--variant" in h.stdout and "--samples" in h.stdout
