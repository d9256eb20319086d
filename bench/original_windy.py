"""The ORIGINAL code's windy double spring pendulum experiment (RPP table: MLP 9.36e-4, EMLP 5.71e-4,
RPP 3.61e-4 val MSE, 10 trials), re-run in jax/objax with the original's own networks.

Runs under the isolated emlp environment (never rpp's; it does not import rpp):

    python3 -m venv /opt/emlp-venv
    /opt/emlp-venv/bin/pip install -r bench/emlp-requirements.txt
    /opt/emlp-venv/bin/pip install --no-deps emlp==1.0.3

Examples:
    /opt/emlp-venv/bin/python bench/original_windy.py --model mlp --trials 1 --epochs 20
    /opt/emlp-venv/bin/python bench/original_windy.py --model emlp --trials 2 --epochs 1000
    /opt/emlp-venv/bin/python bench/original_windy.py --model rpp --rpp-init early --trials 10 \
        --out results/original_windy_rpp.jsonl

What each piece is, and where it comes from (mfinzi/residual-pathway-priors unless said; see
docs/original-code/synthetic.md sections 1, 2, 7):
- Protocol: ``experiments/prior-var-ablation/windy_pendulum_runner.py`` at 5233822 (= 4018c0c) for MLP and
  EMLP (``--network=mlp|emlp``), at b639348 (= 6279d5f) for RPP (it always builds MixedEMLPH):
  ``WindyDoubleSpringPendulum(n_systems=5000, chunk_len=5)``, split ``{'train':500,'val':.1,'test':.1}``,
  full batch 500, ``objax.optimizer.Adam`` (defaults) at constant lr 3e-3, 1000 epochs = 1000 steps,
  final model, ``net_config={'num_layers':3,'ch':128,'group':O2eR3()}``, the reported number is the
  'val' split. The ``mse``/``loss``/``train_op`` functions are those of the runner, line for line.
- Weight decay, by the rule of the runner that wrote each result file: MLP/EMLP (4018c0c l.74-76):
  ``basic_wd`` on names ending ``w_basic``, ``equiv_wd`` on names ending ``w_equiv`` (defaults 1e-4,
  1e-4); MLPH/EMLPH name theirs ``w``/``b``, so this adds nothing: no decay. RPP (b639348 l.69-70):
  ``basic_wd`` 1e-4 on names ending ``_basic``, ``equiv_wd`` 1e-5 on every other parameter (raw
  ``w_equiv``, ``b``, the BiLinear ``w``).
- Dataset, HNN flow: ``HEAD:experiments/trainer/hamiltonian_dynamics.py`` (= 4018c0c, 5233822):
  ``HamiltonianDataset``, ``WindyDoubleSpringPendulum`` (wind_scale 0.01, wind 0.01*(8,5,0)),
  ``BHamiltonianFlow`` (``jax.experimental.ode.odeint``, rtol 1e-4, jax's default atol 1.4e-8, float32),
  dt 0.2, integration time 30 (150 states, 30 chunks of 5), 100 systems per solve, one random chunk per
  trajectory.
- Split: mfinzi/olive-oil-ml ``oil/datasetup/datasets.py`` ``split_dataset`` (l.85-113, HEAD 96412bf),
  its index logic re-implemented on index arrays (sklearn ``train_test_split``, unseeded, i.e. numpy's
  global state).
- MLPH, EMLPH: ``emlp.nn.objax`` of emlp 1.0.3 (PyPI). Against mfinzi/equivariant-MLP
  ``916519f:emlp/nn/objax.py`` (the version the original used) the differences are the rename
  is_regular -> is_permutation, ``gated``/``gate_indices`` accepting a non-SumRep rep, and the import of
  ``Named``/``export`` (emlp.utils instead of oil); ``emlp/groups.py`` differs by the same rename and new
  groups (SL, GL). For these networks (SumReps of O2eR3 tensors, no permutation reps) they compute the
  same thing, so they are used as installed, not vendored.
- RPP: the original's ``MixedEMLPH`` (``rpp/objax.py``), vendored below under its BSD 2-Clause licence,
  in two versions (``--rpp-init``):
  ``early`` (default; ``445eba9:rpp/objax.py`` l.12-76, unchanged at b639348, = ``6279d5f:soft_emlp.py``):
  ``b = U(0,1)*.9/sqrt(nout)``, ``w_equiv = .9*orthogonal``, ``w_basic = .1*w_equiv``,
  ``b_basic = .1*b`` (unprojected), emlp's plain ``GatedNonlinearity``. The b639348 grid that holds the
  table's file had been run by 05-06, before 24f7264 (05-09), so this is the likely version.
  ``released`` (``f1b1910`` = HEAD ``rpp/objax.py`` l.13-93, since 24f7264): ``RPP_SCALE=1e-3``,
  ``b = U(0,1)/sqrt(nout)``, ``w_equiv = orthogonal``, basic parts ``1e-3`` of them, and
  ``RPPGatedNonlinearity`` (a swish free path of gain ``w_basic = 1e-3``, itself decayed as ``_basic``).

Deviations from the original, all of them:
- ``WindyDoubleSpringPendulum.__init__`` set ``self.wind_scale`` *after* ``super().__init__()``, which
  generates the data and calls ``H``, which reads ``self.wind_scale``: generating data failed with that
  code. Here it is set first (the only change to the class); the wind is the default 0.01.
- The pool is generated once with ``np.random.seed(--pool-seed)`` (default 0) for the initial states and
  chunk choice (the original: unseeded) and cached as
  ``~/.cache/rpp/original_windy/trajectories_5000_5_0.2_30_wind0.01_seed0.npz`` (numpy, not torch.save
  under ``~/datasets/ODEDynamics/...``). Every trial and every model reuses it, as the original did.
  The 100-system solves are one ``jax.jit`` of the same ``BHamiltonianFlow`` call, compiled once.
- Each trial ``t`` seeds numpy's and python's global generators and objax's DEFAULT_GENERATOR with ``t``
  before the split and the model build (the original: unseeded split; objax's generator seeded 0 once at
  import, so its trials drew successive inits). So a trial is repeatable, and trial t of different
  models sees the same split.
- The train loader's per-epoch shuffle (torch DataLoader, shuffle=True) is a numpy permutation of the
  500 training chunks (seed ``t``); with one full batch it only reorders the mean. Batches are
  numpy/jax arrays, not torch tensors moved by ``LoaderTo``.
- Also printed: the 'test' split's MSE (the original never evaluated it), the training loss (with decay)
  every ``--log-every`` epochs, timings. Results are printed (and with ``--out`` appended as JSON lines),
  not pickled to ``saved-outputs/``.
- jax 0.4.23 / objax 1.8.0 / emlp 1.0.3 on CPU, not the 2021 versions on a GPU. objax's Adam is the same
  algorithm (eps 1e-8 inside the square root). emlp 1.0.3 calls the removed ``jax.ops.index_update``
  (SwapMatrix only); it is shimmed as ``x.at[idx].set(y)`` as in bench/emlp_reference.py.
- ``--basic-wd`` / ``--equiv-wd`` override the decays (the original's argparse flags); the rule (which
  names are decayed) stays that of the model's runner.

Cost, measured on this 2-core machine (one thread, nice 10, beside two busy jobs): the pool 1.4 s;
MLP 0.27 s/epoch (a 1000-epoch trial 4.6 min; trial 0: train 4.89e-4, val 9.48e-4, test 7.37e-4);
EMLP about 73 s/epoch after a 104 s first epoch, RPP about 57 s/epoch after 82 s (either init), so
about 16-20 h a trial. Nearly all of it is emlp's BiLinear (a per-sample (500, 144, 144) weight
gathered in every field evaluation, 20 per forward solve, more in the adjoint); the projections
``Pw @ w`` take 0.4 ms. Full EMLP/RPP trials want a GPU build of jax, which this venv does not have.

Threads: ``--threads N`` (default 1) sets OMP/OPENBLAS/MKL_NUM_THREADS and, for 1, XLA_FLAGS
``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`` before jax loads; JAX_PLATFORMS
defaults to cpu.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path = [p for p in sys.path if Path(p or ".").resolve() != HERE]  # bench/queue.py shadows stdlib queue


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=("mlp", "emlp", "rpp"), required=True)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--first-trial", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rpp-init", choices=("early", "released"), default="early")
    ap.add_argument("--basic-wd", type=float, default=None, help="default: 1e-4 (every model)")
    ap.add_argument("--equiv-wd", type=float, default=None, help="default: rpp 1e-5, mlp/emlp 1e-4 (a no-op)")
    ap.add_argument("--pool-seed", type=int, default=0)
    ap.add_argument("--log-every", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None, help="append one JSON line per trial")
    return ap


def _set_threads(n: int) -> None:
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[k] = str(n)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    if n == 1:
        flags = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        if flags not in os.environ.get("XLA_FLAGS", ""):
            os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flags).strip()


ARGS = _parser().parse_args() if __name__ == "__main__" else None
_set_threads(ARGS.threads if ARGS is not None else 1)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

if not hasattr(jax.ops, "index_update"):
    jax.ops.index = jnp.index_exp
    jax.ops.index_update = lambda x, idx, y: jnp.asarray(x).at[idx].set(y)

import objax  # noqa: E402
import emlp.nn.objax as nn  # noqa: E402
from emlp.groups import O2eR3  # noqa: E402
from emlp.nn.objax import EMLPH, MLPH  # noqa: E402
from emlp.reps import Rep, Scalar, T  # noqa: E402
from emlp.utils import Named  # noqa: E402
from jax import grad, jit, vmap  # noqa: E402
from jax.experimental.ode import odeint  # noqa: E402
from objax.module import Module  # noqa: E402
from objax.nn.init import orthogonal  # noqa: E402
from objax.variable import TrainVar  # noqa: E402
from sklearn.model_selection import train_test_split  # noqa: E402

CACHE = Path.home() / ".cache" / "rpp" / "original_windy"


# ---- experiments/trainer/hamiltonian_dynamics.py (HEAD = 4018c0c = 5233822), l.28-53 ----

def unpack(z):
    D = jnp.shape(z)[-1]
    assert D % 2 == 0
    d = D // 2
    return z[..., :d], z[..., d:]


def pack(q, p_or_v):
    return jnp.concatenate([q, p_or_v], axis=-1)


def symplectic_form(z):
    q, p = unpack(z)
    return pack(p, -q)


def hamiltonian_dynamics(hamiltonian, z, t):
    return symplectic_form(grad(hamiltonian)(z))


def BHamiltonianFlow(H, z0, T, tol: float = 1e-4):
    dynamics = jit(vmap(jit(partial(hamiltonian_dynamics, H)), (0, None)))
    return odeint(dynamics, z0, T, rtol=tol).transpose((1, 0, 2))


# ---- HamiltonianDataset + WindyDoubleSpringPendulum, same file l.60-191 ----

class WindyDoubleSpringPendulum:
    def __init__(self, wind_scale: float = 0.01, n_systems: int = 100, chunk_len: int = 5, dt: float = 0.2,
                 integration_time: float = 30, regen: bool = False, seed: int = 0):
        self.wind_scale = wind_scale
        filename = CACHE / (f"trajectories_{n_systems}_{chunk_len}_{dt}_{integration_time}"
                            f"_wind{wind_scale}_seed{seed}.npz")
        self.gen_seconds: float | None = None
        if filename.exists() and not regen:
            Zs = np.load(filename)["Zs"]
        else:
            t0 = time.perf_counter()
            np.random.seed(seed)
            zs = self.generate_trajectory_data(n_systems, dt, integration_time)
            Zs = np.asarray(self.chunk_training_data(zs, chunk_len))
            self.gen_seconds = time.perf_counter() - t0
            CACHE.mkdir(parents=True, exist_ok=True)
            tmp = filename.with_suffix(".tmp.npz")
            np.savez(tmp, Zs=Zs)
            tmp.replace(filename)
        self.filename = filename
        self.Zs = Zs
        self.T = np.asarray(jnp.arange(0, chunk_len * dt, dt))
        self.rep_in = 4 * T(1)
        self.rep_out = T(0)
        self.symmetry = O2eR3()

    def __len__(self) -> int:
        return self.Zs.shape[0]

    def generate_trajectory_data(self, n_systems: int, dt: float, integration_time: float, bs: int = 100):
        n_gen = 0
        bs = min(bs, n_systems)
        ts = jnp.arange(0, integration_time, dt)
        flow = jax.jit(lambda z0s: BHamiltonianFlow(self.H, z0s, ts))
        z_batches = []
        while n_gen < n_systems:
            z0s = self.sample_initial_conditions(bs)
            z_batches.append(flow(jnp.asarray(z0s)))
            n_gen += bs
        return jnp.concatenate(z_batches, axis=0)[:n_systems]

    def chunk_training_data(self, zs, chunk_len: int):
        zs = np.asarray(zs)
        batch_size, traj_len, *z_dim = zs.shape
        n_chunks = traj_len // chunk_len
        chunk_idx = np.random.randint(0, n_chunks, (batch_size,))
        chunked_zs = np.stack(np.split(zs, n_chunks, axis=1))
        return chunked_zs[chunk_idx, np.arange(batch_size)]

    def H(self, z):
        g = 1
        wind = self.wind_scale * jnp.array([8, 5, 0.])
        m1, m2, k1, k2, l1, l2 = 1, 1, 1, 1, 1, 1
        x, p = unpack(z)
        p1, p2 = unpack(p)
        x1, x2 = unpack(x)
        ke = .5 * (p1 ** 2).sum(-1) / m1 + .5 * (p2 ** 2).sum(-1) / m2
        ke += x1 @ wind + x2 @ wind
        pe = .5 * k1 * (jnp.sqrt((x1 ** 2).sum(-1)) - l1) ** 2
        pe += k2 * (jnp.sqrt(((x1 - x2) ** 2).sum(-1)) - l2) ** 2
        pe += m1 * g * x1[..., 2] + m2 * g * x2[..., 2]
        return (ke + pe).sum()

    def sample_initial_conditions(self, bs: int) -> np.ndarray:
        x1 = np.array([0, 0, -1.5]) + .2 * np.random.randn(bs, 3)
        x2 = np.array([0, 0, -3.]) + .2 * np.random.randn(bs, 3)
        p = .4 * np.random.randn(bs, 6)
        return np.concatenate([x1, x2, p], axis=-1)


# ---- olive-oil-ml oil/datasetup/datasets.py split_dataset (l.85-113), on indices ----

def split_dataset(n: int, splits: dict[str, float]) -> dict[str, np.ndarray]:
    int_splits = {k: (int(np.round(v * n)) if ((v <= 1) and (v > 0)) else v) for k, v in splits.items()}
    assert sum(int_splits.values()) <= n
    indices = np.arange(n)
    out = {}
    for name, count in sorted(int_splits.items(), reverse=True, key=lambda kv: kv[1]):
        if count == len(indices) or count == -1:
            new_ids, indices = indices, indices[:0]
        else:
            indices, new_ids = train_test_split(indices, test_size=count, stratify=None)
        out[name] = new_ids
    return out


# ---- rpp/objax.py MixedEMLPH: 445eba9 l.12-76 ("early") and f1b1910 l.13-93 ("released") ----
# Copyright (c) 2021, Marc Finzi, Gregory Benton, Andrew Gordon Wilson. All rights reserved.
# BSD 2-Clause License (mfinzi/residual-pathway-priors LICENSE): redistribution with or without
# modification permitted provided this notice is retained. THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT
# HOLDERS AND CONTRIBUTORS "AS IS" AND ANY EXPRESS OR IMPLIED WARRANTIES ARE DISCLAIMED.

RPP_INITS = {"early": (0.9, 0.1), "released": (1.0, 1e-3)}


class MixedLinear(Module):
    def __init__(self, repin, repout, gain: float, basic_scale: float):
        nin, nout = repin.size(), repout.size()
        self.b = TrainVar(objax.random.uniform((nout,)) * gain / jnp.sqrt(nout))
        self.w_equiv = TrainVar(orthogonal((nout, nin)) * gain)
        self.rep_W = repout << repin
        self.w_basic = TrainVar(self.w_equiv.value * basic_scale)
        self.b_basic = TrainVar(self.b.value * basic_scale)
        self.Pb = repout.equivariant_projector()
        self.Pw = self.rep_W.equivariant_projector()

    def __call__(self, x):
        W = (self.Pw @ self.w_equiv.value.reshape(-1)).reshape(*self.w_equiv.value.shape)
        b = self.Pb @ self.b.value
        return x @ (W.T + self.w_basic.value.T) + b + self.b_basic.value


def swish(x):
    return jax.nn.sigmoid(x) * x


class RPPGatedNonlinearity(Module):
    def __init__(self, rep, basic_scale: float):
        super().__init__()
        self.rep = rep
        self.w_basic = TrainVar(jnp.ones(self.rep.size()) * basic_scale)

    def __call__(self, values):
        gate_scalars = values[..., nn.gate_indices(self.rep)]
        gated_activations = jax.nn.sigmoid(gate_scalars) * values[..., :self.rep.size()]
        return gated_activations + self.w_basic.value * swish(values[..., :self.rep.size()])


class MixedEMLPBlock(Module):
    def __init__(self, rep_in, rep_out, init: str):
        super().__init__()
        gain, basic_scale = RPP_INITS[init]
        self.mixedlinear = MixedLinear(rep_in, nn.gated(rep_out), gain, basic_scale)
        self.bilinear = nn.BiLinear(nn.gated(rep_out), nn.gated(rep_out))
        self.nonlinearity = (nn.GatedNonlinearity(rep_out) if init == "early"
                             else RPPGatedNonlinearity(rep_out, basic_scale))

    def __call__(self, x):
        lin = self.mixedlinear(x)
        preact = self.bilinear(lin) + lin
        return self.nonlinearity(preact)


class MixedEMLP(Module, metaclass=Named):
    def __init__(self, rep_in, rep_out, group, ch=384, num_layers: int = 3, init: str = "early"):
        super().__init__()
        self.rep_in = rep_in(group)
        self.rep_out = rep_out(group)
        self.G = group
        if isinstance(ch, int):
            middle_layers = num_layers * [nn.uniform_rep(ch, group)]
        elif isinstance(ch, Rep):
            middle_layers = num_layers * [ch(group)]
        else:
            middle_layers = [(c(group) if isinstance(c, Rep) else nn.uniform_rep(c, group)) for c in ch]
        reps = [self.rep_in] + middle_layers
        self.network = nn.Sequential(
            *[MixedEMLPBlock(rin, rout, init) for rin, rout in zip(reps, reps[1:])],
            MixedLinear(reps[-1], self.rep_out, *RPP_INITS[init]),
        )

    def __call__(self, S, training=True):
        return self.network(S)


class MixedEMLPH(MixedEMLP):
    def H(self, x):
        return self.network(x).sum()

    def __call__(self, x):
        return self.H(x)


# ---- the runner ----

def decay_rule(model: str) -> tuple[Callable[[str], bool], Callable[[str], bool], float, float]:
    """(is_basic, is_equiv, default basic_wd, default equiv_wd) of the runner that wrote the model's file."""
    if model == "rpp":
        return (lambda k: k.endswith("_basic")), (lambda k: not k.endswith("_basic")), 1e-4, 1e-5
    return (lambda k: k.endswith("w_basic")), (lambda k: k.endswith("w_equiv")), 1e-4, 1e-4


def build(model: str, ds: WindyDoubleSpringPendulum, rpp_init: str) -> Module:
    net_config = {"num_layers": 3, "ch": 128, "group": ds.symmetry}
    if model == "rpp":
        return MixedEMLPH(ds.rep_in, Scalar, init=rpp_init, **net_config)
    if model == "emlp":
        return EMLPH(ds.rep_in, Scalar, **net_config)
    return MLPH(ds.rep_in, Scalar, **net_config)


def batch(ds: WindyDoubleSpringPendulum, ids: np.ndarray):
    z = ds.Zs[ids]
    return (jnp.asarray(z[:, 0]), jnp.asarray(np.broadcast_to(ds.T, (len(ids), len(ds.T))))), jnp.asarray(z)


def run_trial(args: argparse.Namespace, ds: WindyDoubleSpringPendulum, trial: int) -> dict:
    t_start = time.perf_counter()
    np.random.seed(trial)
    random.seed(trial)
    objax.random.DEFAULT_GENERATOR.seed(trial)
    split = split_dataset(len(ds), {"train": 500, "val": .1, "test": .1})
    t0 = time.perf_counter()
    model = build(args.model, ds, args.rpp_init)
    build_s = time.perf_counter() - t0
    is_basic, is_equiv, basic_default, equiv_default = decay_rule(args.model)
    basic_wd = basic_default if args.basic_wd is None else args.basic_wd
    equiv_wd = equiv_default if args.equiv_wd is None else args.equiv_wd
    names = list(model.vars().keys())
    n_params = int(sum(v.value.size for v in model.vars().values()))
    print(f"  trial {trial}: built in {build_s:.1f} s, {n_params} parameters; decayed: "
          f"basic_wd {basic_wd:g} on {sum(map(is_basic, names))} tensors, "
          f"equiv_wd {equiv_wd:g} on {sum(map(is_equiv, names))} of {len(names)}", flush=True)

    opt = objax.optimizer.Adam(model.vars())
    lr = 3e-3

    @objax.Jit
    @objax.Function.with_vars(model.vars())
    def mse(minibatch):
        (z0, ts), true_zs = minibatch
        pred_zs = BHamiltonianFlow(model, z0, ts[0])
        return jnp.mean((pred_zs - true_zs) ** 2)

    @objax.Jit
    @objax.Function.with_vars(model.vars())
    def loss(minibatch):
        (z0, ts), true_zs = minibatch
        pred_zs = BHamiltonianFlow(model, z0, ts[0])
        mse = jnp.mean((pred_zs - true_zs) ** 2)
        basic_l2 = sum((v.value ** 2).sum() for k, v in model.vars().items() if is_basic(k))
        equiv_l2 = sum((v.value ** 2).sum() for k, v in model.vars().items() if is_equiv(k))
        return mse + (basic_wd * basic_l2) + (equiv_wd * equiv_l2)

    grad_and_val = objax.GradValues(loss, model.vars())

    @objax.Jit
    @objax.Function.with_vars(model.vars() + opt.vars())
    def train_op(batch, lr):
        g, v = grad_and_val(batch)
        opt(lr=lr, grads=g)
        return v

    shuffle = np.random.default_rng(trial)
    losses: list[float] = []
    t_train = time.perf_counter()
    first_epoch_s = 0.0
    for epoch in range(args.epochs):
        tr_loss_wd = float(np.mean([train_op(batch(ds, shuffle.permutation(split["train"])), lr)]))
        losses.append(tr_loss_wd)
        if epoch == 0:
            first_epoch_s = time.perf_counter() - t_train
        if (epoch + 1) % args.log_every == 0 or epoch == 0 or epoch + 1 == args.epochs:
            print(f"    epoch {epoch + 1:5d}  train loss (with decay) {tr_loss_wd:.4e}  "
                  f"[{time.perf_counter() - t_train:.1f} s]", flush=True)
    train_s = time.perf_counter() - t_train
    val_mse = float(mse(batch(ds, split["val"])))
    train_mse = float(mse(batch(ds, split["train"])))
    test_mse = float(mse(batch(ds, split["test"])))
    wall = time.perf_counter() - t_start
    steady = (train_s - first_epoch_s) / max(1, args.epochs - 1)
    return {"model": args.model, "rpp_init": args.rpp_init if args.model == "rpp" else None, "trial": trial,
            "epochs": args.epochs, "basic_wd": basic_wd, "equiv_wd": equiv_wd, "train_mse": train_mse,
            "val_mse": val_mse, "test_mse": test_mse, "final_train_loss_wd": losses[-1],
            "loss_every_epoch": losses, "wall_s": wall, "build_s": build_s, "first_epoch_s": first_epoch_s,
            "s_per_epoch": steady, "n_params": n_params, "threads": args.threads, "pool": str(ds.filename)}


def main(args: argparse.Namespace) -> int:
    versions = {m: sys.modules[m].__version__ for m in ("jax", "jaxlib", "objax", "emlp", "numpy")}
    print(f"original windy pendulum: model {args.model}"
          + (f" (rpp init {args.rpp_init})" if args.model == "rpp" else "")
          + f", trials {args.first_trial}..{args.first_trial + args.trials - 1}, {args.epochs} epochs, "
          f"threads {args.threads}, {versions}", flush=True)
    t0 = time.perf_counter()
    ds = WindyDoubleSpringPendulum(n_systems=5000, chunk_len=5, seed=args.pool_seed)
    if ds.gen_seconds is not None:
        print(f"generated the pool {ds.Zs.shape} in {ds.gen_seconds:.1f} s -> {ds.filename}", flush=True)
    else:
        print(f"loaded the pool {ds.Zs.shape} in {time.perf_counter() - t0:.1f} s from {ds.filename}", flush=True)
    rows = []
    for trial in range(args.first_trial, args.first_trial + args.trials):
        row = run_trial(args, ds, trial)
        rows.append(row)
        print(f"trial {trial}: train MSE {row['train_mse']:.4e}  val MSE {row['val_mse']:.4e}  "
              f"test MSE {row['test_mse']:.4e}  wall {row['wall_s']:.1f} s "
              f"(build {row['build_s']:.1f} s, first epoch {row['first_epoch_s']:.1f} s, "
              f"{row['s_per_epoch']:.3f} s/epoch after)", flush=True)
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            with args.out.open("a") as f:
                f.write(json.dumps(row | {"versions": versions}) + "\n")
    ddof = 1 if len(rows) > 1 else 0
    for key in ("train_mse", "val_mse", "test_mse", "wall_s"):
        vals = np.array([r[key] for r in rows])
        print(f"{key:9s} mean {vals.mean():.4e} +- {vals.std(ddof=ddof):.4e} (std, ddof={ddof}, n={len(rows)})")
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
