"""Windy double spring pendulum (RPP paper section 6.2): Hamiltonian networks on a system whose O(2)
symmetry about z is broken by a small constant wind.

Two unit masses hang from the origin on unit springs; ``z = (x1, x2, p1, p2)`` is four vectors of
O2eR3 and the energy is (all constants 1, as in the original code)

    H = |p1|^2/2 + |p2|^2/2 + (|x1| - 1)^2/2 + (|x1 - x2| - 1)^2 + x1_z + x2_z + w.(x1 + x2)

with the wind ``w = wind_scale * (8, 5, 0)`` the only term that is not invariant to rotations about z
(``wind_scale=0``: the exactly symmetric double spring pendulum). Initial states are ``x1 = (0,0,-1.5)
+ 0.2 N``, ``x2 = (0,0,-3) + 0.2 N``, ``p = 0.4 N``; each trajectory (``dt`` 0.2 over 30 time units,
integrated to 1e-9 with scipy) gives one random chunk of ``chunk_len`` = 5 states. A model is an
energy network (MLPH / EMLPH / RPPEMLPH); its loss is the MSE between the chunk and the flow of its
Hamiltonian vector field from the chunk's first state (torchdiffeq, through the solver), plus the
prior penalty / n_train. Original code: 500 training chunks, bs 500, objax's Adam 3e-3 (``optimizer:
objax_adam``; torch's Adam is the default), ch 128, 3 layers; val MSE (10 trials) MLP 9.36e-4, EMLP
5.71e-4, RPP 3.61e-4.
"""
from __future__ import annotations

import time

import numpy as np

from .datacache import cached_array, source_digest
from .experiment import Experiment, Param
from .models import build_model
from .params import group_param, model_params, optimizer_param, prior_params, training_params
from .training import make_optimizer, train_map

GROUPS = ("O2eR3", "SO2eR3", "SO3")  # SO3: misspecified (gravity leaves only O(2) about z)
WIND = (8.0, 5.0, 0.0)


def energy_grad(z: np.ndarray, wind_scale: float) -> np.ndarray:
    """dH/dz for states ``z`` ``(n, 12)`` (float64)."""
    x1, x2, p1, p2 = z[:, 0:3], z[:, 3:6], z[:, 6:9], z[:, 9:12]
    w = wind_scale * np.asarray(WIND)
    r1 = np.linalg.norm(x1, axis=1, keepdims=True)
    d = x1 - x2
    r12 = np.linalg.norm(d, axis=1, keepdims=True)
    g_spring1 = (r1 - 1.0) * x1 / r1
    g_spring2 = 2.0 * (r12 - 1.0) * d / r12
    ez = np.array([0.0, 0.0, 1.0])
    dx1 = g_spring1 + g_spring2 + ez + w
    dx2 = -g_spring2 + ez + w
    return np.concatenate([dx1, dx2, p1, p2], axis=1)


def energy(z: np.ndarray, wind_scale: float) -> np.ndarray:
    """H of states ``z`` ``(n, 12)``."""
    x1, x2, p1, p2 = z[:, 0:3], z[:, 3:6], z[:, 6:9], z[:, 9:12]
    w = wind_scale * np.asarray(WIND)
    return (0.5 * (p1**2).sum(1) + 0.5 * (p2**2).sum(1) + 0.5 * (np.linalg.norm(x1, axis=1) - 1) ** 2
            + (np.linalg.norm(x1 - x2, axis=1) - 1) ** 2 + x1[:, 2] + x2[:, 2] + (x1 + x2) @ w)


def make_chunks(n: int, seed: int, wind_scale: float, chunk_len: int = 5, dt: float = 0.2,
                integration_time: float = 30.0) -> np.ndarray:
    """``(n, chunk_len, 12)``: one random chunk of consecutive states from each of ``n`` trajectories."""
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(seed)
    x1 = np.array([0.0, 0.0, -1.5]) + 0.2 * rng.standard_normal((n, 3))
    x2 = np.array([0.0, 0.0, -3.0]) + 0.2 * rng.standard_normal((n, 3))
    z0 = np.concatenate([x1, x2, 0.4 * rng.standard_normal((n, 6))], axis=1)
    ts = np.arange(0.0, integration_time - 1e-9, dt)

    def field(_t, flat):
        z = flat.reshape(n, 12)
        g = energy_grad(z, wind_scale)
        return np.concatenate([g[:, 6:], -g[:, :6]], axis=1).reshape(-1)

    sol = solve_ivp(field, (0.0, ts[-1]), z0.reshape(-1), t_eval=ts, rtol=1e-9, atol=1e-9, method="DOP853")
    if not sol.success:
        raise RuntimeError(f"trajectory integration failed: {sol.message}")
    zs = sol.y.reshape(n, 12, -1).transpose(0, 2, 1)  # (n, T, 12)
    n_chunks = zs.shape[1] // chunk_len
    pick = rng.integers(0, n_chunks, n)
    starts = pick * chunk_len
    return np.stack([zs[i, s:s + chunk_len] for i, s in enumerate(starts)])


POOL_SIZE, POOL_SEED = 5000, 0


def make_pool_original(n: int, seed: int, wind_scale: float, chunk_len: int = 5, dt: float = 0.2,
                       integration_time: float = 30.0) -> np.ndarray:
    """The original code's data (``hamiltonian_dynamics.py``): ``(n, chunk_len, 12)`` chunks of
    trajectories integrated in float32 with dopri5 at rtol 1e-4, atol 1.4e-8 (jax ``odeint``'s), 100
    systems per solve, so the targets carry the solver's error. Generated once and shared by every
    trial and model, as the original's cached file was."""
    import torch
    from torchdiffeq import odeint

    rng = np.random.default_rng(seed)
    x1 = np.array([0.0, 0.0, -1.5]) + 0.2 * rng.standard_normal((n, 3))
    x2 = np.array([0.0, 0.0, -3.0]) + 0.2 * rng.standard_normal((n, 3))
    z0 = np.concatenate([x1, x2, 0.4 * rng.standard_normal((n, 6))], axis=1).astype(np.float32)
    ts = torch.arange(0.0, integration_time - 1e-6, dt, dtype=torch.float32)
    w = torch.tensor(WIND, dtype=torch.float32) * wind_scale
    ez = torch.tensor([0.0, 0.0, 1.0])

    def field(_t, z):
        x1, x2, p1, p2 = z[:, 0:3], z[:, 3:6], z[:, 6:9], z[:, 9:12]
        r1 = x1.norm(dim=1, keepdim=True)
        d = x1 - x2
        r12 = d.norm(dim=1, keepdim=True)
        g2 = 2.0 * (r12 - 1.0) * d / r12
        dx1 = (r1 - 1.0) * x1 / r1 + g2 + ez + w
        dx2 = -g2 + ez + w
        return torch.cat([p1, p2, -dx1, -dx2], dim=1)

    with torch.no_grad():
        zs = torch.cat([odeint(field, torch.from_numpy(z0[i:i + 100]), ts, method="dopri5", rtol=1e-4, atol=1.4e-8)
                        for i in range(0, n, 100)], dim=1).transpose(0, 1).numpy()  # (n, T, 12)
    n_chunks = zs.shape[1] // chunk_len
    starts = rng.integers(0, n_chunks, n) * chunk_len
    return np.stack([zs[i, s:s + chunk_len] for i, s in enumerate(starts)])


def original_pool(wind_scale: float, chunk_len: int = 5, dt: float = 0.2) -> np.ndarray:
    """The ``protocol: original`` pool, ``make_pool_original(POOL_SIZE, POOL_SEED, ...)``, made once per
    machine and torch / torchdiffeq version and then read from the rpp data cache (it costs ~25 s a job)."""
    import torch
    import torchdiffeq

    key = {"n": POOL_SIZE, "seed": POOL_SEED, "wind_scale": float(wind_scale), "chunk_len": int(chunk_len),
           "dt": float(dt), "torch": torch.__version__, "torchdiffeq": torchdiffeq.__version__,
           "code": source_digest(make_pool_original)}  # an edit of the generator is a new pool
    return cached_array("windy-pool-original", key,
                        lambda: make_pool_original(POOL_SIZE, POOL_SEED, wind_scale, chunk_len, dt))


def original_split(cfg: dict) -> np.ndarray:
    """``protocol: original``: the seed's ``n_train + 2 n_test`` chunks of the pool (train, val, test in order)."""
    pool = original_pool(cfg["wind_scale"], cfg["chunk_len"], cfg["dt"])
    pick = np.random.default_rng(1000 + cfg["seed"]).permutation(POOL_SIZE)
    return pool[pick[:cfg["n_train"] + 2 * cfg["n_test"]]]


def original_model_cfg(cfg: dict) -> dict:
    """``protocol: original``: the original runner's models -- emlp's full bilinear layers, decayed with the
    equivariant weights in RPP (its penalty covered every parameter not named *_basic); objax-initialised MLPs."""
    return {**cfg, "bilinear_rank": 0, "bilinear_prior_var": cfg["equiv_prior_var"], "mlp_init": "xavier"}


def flow(model, z0, ts, method: str, rtol: float):
    """States ``(T, batch, 12)`` of the model's Hamiltonian flow from ``z0`` at times ``ts``."""
    from torchdiffeq import odeint

    return odeint(lambda _t, z: model.dynamics(z), z0, ts, method=method, rtol=rtol, atol=rtol)


def run(cfg: dict, log) -> dict:
    import torch

    from rpp.groups import O2eR3, by_name
    from rpp.reps import Scalar, V

    torch.manual_seed(cfg["seed"])
    device = torch.device(log.device)
    G = by_name(cfg["group"])
    rep_in = (4 * V)(G)
    n_tr, n_te = cfg["n_train"], cfg["n_test"]
    original = cfg["protocol"] == "original"
    val = None
    if original:  # one pool, a random train / val / test split of it per trial; the paper reported val
        if n_tr + 2 * n_te > POOL_SIZE:
            raise ValueError(f"protocol original: n_train + 2 n_test must be at most the pool's {POOL_SIZE}")
        data = torch.as_tensor(original_split(cfg), dtype=torch.float32, device=device)
        train, val, test = data[:n_tr], data[n_tr:n_tr + n_te], data[n_tr + n_te:]
        mcfg = original_model_cfg(cfg)
    else:
        chunks = make_chunks(n_tr + n_te, 1000 + cfg["seed"], cfg["wind_scale"], cfg["chunk_len"], cfg["dt"])
        data = torch.as_tensor(chunks, dtype=torch.float32, device=device)
        train, test = data[:n_tr], data[n_tr:]
        mcfg = cfg
    ts = torch.arange(cfg["chunk_len"], dtype=torch.float32, device=device) * cfg["dt"]

    t0 = time.perf_counter()
    model = build_model(cfg["model"], rep_in, Scalar(G), G, mcfg, hamiltonian=True).to(device)
    build_s = time.perf_counter() - t0
    opt = make_optimizer(model.parameters(), cfg, model)
    bs = min(cfg["batch_size"], n_tr)

    def mse(batch) -> torch.Tensor:
        pred = flow(model, batch[:, 0], ts, cfg["method"], cfg["rtol"]).transpose(0, 1)
        return ((pred - batch) ** 2).mean()

    def split_mse(split) -> float:
        with torch.no_grad():  # the vector field still takes its gradient inside, without a graph
            return float(sum(mse(b) * len(b) for b in split.split(bs)) / len(split))

    from rpp.nn import equivariance_error, free_fractions

    # the energy's invariance under rotations about z, the symmetry the wind breaks (for any model group)
    G_err = O2eR3()
    rep_err = (4 * V)(G_err)

    def evaluate() -> dict[str, float]:
        res = {"test_mse": split_mse(test),
               "equivariance_error": equivariance_error(model, rep_err, Scalar(G_err), G_err, test[:500, 0])}
        res.update({f"free_fraction_L{i}": v for i, v in enumerate(free_fractions(model).values())})
        return res

    if not train_map(model, opt, n_tr, cfg, log, lambda idx: mse(train[idx]), evaluate):
        return {}
    out = {"test_mse": split_mse(test), "build_s": build_s, "params": sum(p.numel() for p in model.parameters())}
    if val is not None:
        out["val_mse"] = split_mse(val)
    return out


EXPERIMENT = Experiment(
    name="windy_pendulum",
    doc="Windy double spring pendulum: HNN energies MLP vs EMLP vs RPP-EMLP, rollout MSE",
    run=run,
    params={
        **model_params("rpp", ch=128, help="energy network"),
        "protocol": Param("str", "ours", "ours: fresh exact data per seed, a test set; original: the "
                          "original runner's pooled rtol-1e-4 data, val split, full bilinear layers, "
                          "their weight decay on RPP's bilinear weights, objax MLP init",
                          choices=("ours", "original"), since="0.2"),
        "group": group_param("O2eR3", GROUPS),
        "wind_scale": Param("float", 0.01, "wind strength (0: the exactly O(2)-symmetric pendulum)", min=0),
        "n_train": Param("int", 500, "training chunks", min=1),
        "n_test": Param("int", 500, "test chunks", min=1),
        "chunk_len": Param("int", 5, "states per chunk", min=2),
        "dt": Param("float", 0.2, "time between states", min=0),
        **training_params(epochs=2000, eval_every=20),
        # the original runner's weight decays 1e-4 on both paths at 500 examples: variance 1/(2 n wd) = 10
        **prior_params(equiv=10.0, basic=10.0),
        "method": Param("str", "dopri5", "torchdiffeq solver of the model's flow", choices=("dopri5", "rk4")),
        "rtol": Param("float", 1e-4, "solver tolerance (dopri5; the original's)", min=0),
        "baseline_prior_var": Param("float", None, "MLP / EMLP: a Gaussian prior of this variance on every "
                                    "parameter (None: flat, as the original's final runner; 10 = its "
                                    "earlier runner's decay 1e-4 on all but *_basic at 500 examples)",
                                    min=0, since="0.4"),
        **optimizer_param(),
        "rpp_init": Param("str", "head", "RPP's initialisation: head: the released MixedEMLP (free path 1e-3 "
                          "times its own orthogonal matrix, RPP gated nonlinearities); early: the version before "
                          "24f7264, most likely the one behind the paper's windy-pendulum number (free path 0.1 "
                          "times the layer's unprojected 0.9-scaled init, emlp's plain gated nonlinearities)",
                          choices=("head", "early"), since="0.5"),
    },
)
