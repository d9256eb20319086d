"""MuJoCo (gymnasium v5) state and action symmetries for the RPP-EMLP policies and critics.

``get(env_id, variant)`` returns an :class:`EnvSymmetry`: the group, the representations on the state
features, the actions, the hidden layers and the policy's log-std head, the map from a raw v5
observation to the state features, and the permutation between the rep's action layout and the
env's action order::

    from rpp.rl import symmetries
    sym = symmetries.get("Walker2d-v5", variant="verified")     # or variant="paper"
    env = gymnasium.make(sym.env_id, **sym.env_kwargs)
    s = sym.features(obs)                      # (..., obs_dim) -> (..., sym.state_dim), numpy or torch
    a_env = sym.actions_to_env(a_rep)          # the rep's action layout -> the env's action order
    sym.state_rep.rho(g) @ s                   # g = sym.group.samples(1)[0]

Variants
--------
``paper``: the representations of the original code (mfinzi/residual-pathway-priors,
``RL/representations.py``, ``environment_symmetries``, written for the v2 envs, whose observations
begin with the v5 ones), translated literally: same groups (emlp's ``Z(n)`` = ``rpp.groups.Z(n)``,
generator ``roll(eye(n), 1, axis=0)``), same state features (``state_transform``: a permutation that
puts left/right or leg copies next to each other; for Humanoid the root quaternion becomes a 3x3
rotation matrix, ``quat2rot``), same action layouts (``action_transform``), same ``middle_rep``
(the 256-wide hidden rep of both hidden layers when ``train_rpp.py`` runs without ``--old_rep``)
and ``action_std_rep`` (``None`` in the code means "same as ``action_rep``", see
``RL/jax_rl/networks/policies.py``). The code is followed wherever it and the paper's description
differ. (The paper's appendix text could not be consulted when this module was written; the
descriptions it was compared with -- SO(2) for Humanoid, a rotation-matrix state for Ant -- match the
code's *commented-out* entries, not its live ones.) Where that matters:

* Ant: the live entry is ``Z(4)`` acting by a pure cyclic leg permutation on a 27-dim state that
  keeps the quaternion (``ant_state_transform2``); the commented-out entry (``SO(2)``, quaternion ->
  rotation matrix, ``ant_state_transform``) is not used, so neither variant here has a matrix for Ant.
* Humanoid: the live entry is ``Z(2)`` (meant as a left/right mirror) on the 50-dim state with the
  root rotation matrix (``humanoid_state_transform`` + ``humanoid_state_perm``); the commented-out
  ``SO(2)`` entries are not used (the verified variant below has both the rotations and a mirror).
* Swimmer: ``Z(2)`` only ("Focus just on LR symmetry now, to add front back later").
* Hopper, HalfCheetah, Swimmer give the log-std head scalars (``action_std_rep = n*T(0)``); Walker2d,
  Ant and Humanoid have no ``action_std_rep``, so the code uses ``action_rep`` (for Humanoid that
  includes sign flips, kept in ``paper``).

``verified``: the same features and, where possible, the same layouts, with the representations
corrected wherever the original's are not symmetries of the v5 dynamics (checked one step at a time
in the simulator: ``python -m rpp.rl.symcheck ENV``):

* Swimmer: the mirror y -> -y negates vy (the original keeps vy invariant).
* Ant: the 90-degree rotation also rotates the root (quaternion vector part, (vx, vy), (wx, wy)) and
  flips the sign of the ankles whose joint ranges have opposite signs (the original permutes legs
  only); the ankle log-stds permute without the signs.
* Humanoid: O(2) about the world z axis: rotations (root matrix M -> Rz M: the world rotates, the body
  frame does not) and the true mirror y -> -y (M -> F M F, F = diag(1, -1, 1)), with signs derived from
  the joint axes in humanoid.xml. The original's Z(2) swaps world x and y *and* body x and y (its
  ``vector3 = T(1) + T(0)`` of Z(2)), has the wrong signs on abdomen_z, hip_x and shoulder2, and gives
  the log-std head the action rep (so a mirrored state flips the sign of some log-stds).
* Hopper, HalfCheetah, Walker2d: identical to ``paper`` (the Walker2d leg swap is exact; the Hopper and
  HalfCheetah front/back mirrors are *soft* symmetries: no exact one exists, see the table).

Summary: one-step error ``|step(T s, A a) - T step(s, a)| / |step(s, a)|`` on the raw state over 30
random reachable states (``python -m rpp.rl.symcheck ENV --variant V``: defaults ``--samples 30
--seed 0 --walk 10``; gymnasium 1.4.0, mujoco 4.0.1), median / max:

============== ========================= ===== ====== ============================== =====================
env            group (verified)          state action verified                       paper
============== ========================= ===== ====== ============================== =====================
Hopper-v5      Z(2) mirror x -> -x          11      3 0.84 / 2.0 (soft)              same as verified
HalfCheetah-v5 Z(2) mirror x -> -x          17      6 0.26 / 1.3 (soft)              same as verified
Walker2d-v5    Z(2) left/right leg swap     17      6 8e-16 / 6e-15 (exact)          same as verified
Swimmer-v5     Z(2) mirror y -> -y           8      2 2e-16 / 2e-15 (exact)          0.17 / 0.51
Ant-v5         Z(4) rotation by 90 deg      27      8 2e-16 / 2e-15 (exact)          3.0 / 5.3
Humanoid-v5    O(2) about z                 50     17 mirror 6.9e-3 / 1.8e-2;        0.61 / 1.2
                                                      rotations 2e-15 / 1.4e-2
============== ========================= ===== ====== ============================== =====================

(Humanoid rotations: exact without contacts and with ``--cone elliptic`` (max 4e-15); MuJoCo's default
pyramidal friction cone is not rotation invariant, up to 1.4e-2 at contacts. Humanoid mirror: the
model's left and right sides differ in two constants; equalised, the median drops to 3e-7.)
The measured numbers are in each env's docstring (``help(symmetries.ant)``) and in
tests/test_rl_symmetries.py, which pins them.

Conventions
-----------
* Observations are the v5 defaults except the ``env_kwargs`` (Ant drops the contact forces, Humanoid
  the cinert/cvel/qfrc_actuator/cfrc_ext blocks, as the original's state transforms did by slicing);
  ``features`` also accepts the default full observation and drops the extra entries in the same way.
  The original's MLPs saw the raw v2 observation: ``original_kwargs`` makes the v5 one with the same
  information (Humanoid: all but the contact forces, which were zero in v2; 270 entries; the other envs:
  ``env_kwargs``, since Ant's v2 contact forces were zero too), and ``features`` accepts it.
* Every raw observation used here is ``qpos[k:], qvel`` (``k = excluded_qpos`` root coordinates the
  dynamics do not depend on); Hopper/Walker2d clip the velocities in their observations to [-10, 10],
  the checks use the unclipped ones.
* Quaternions are MuJoCo's (w, x, y, z), body-to-world; the rotation matrix is row-major,
  ``M[i, j]`` = world axis i, body axis j (the original's ``quat2rot(q).reshape(-1)``).
* ``action_rep`` acts on the rep's action layout: ``a_rep = actions_from_env(a_env)``; the layout
  tables list, for each rep position, the env action index.

State and action layouts
------------------------
(feature index -> source in the raw observation -> meaning -> rep; generated from the specs below when
the module is imported, also in each env's docstring, e.g. ``help(symmetries.humanoid)``)
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch

from rpp.groups import Group, Z
from rpp.reps import Atom, BlockV, Prim, PseudoScalar, Rep, Scalar, T, V

__all__ = ["ENVS", "VARIANTS", "EnvSymmetry", "get", "all_symmetries", "ant_z4_group", "humanoid_o2_group",
           "quat_to_matrix", "matrix_to_quat", "quat_mul", "hopper", "half_cheetah", "walker2d", "swimmer",
           "ant", "humanoid"]

ENVS = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Swimmer-v5", "Ant-v5", "Humanoid-v5")
VARIANTS = ("verified", "paper")

_DT = torch.float64
HUMANOID_KWARGS = {"include_cinert_in_observation": False, "include_cvel_in_observation": False,
                   "include_qfrc_actuator_in_observation": False, "include_cfrc_ext_in_observation": False}
ANT_KWARGS = {"include_cfrc_ext_in_observation": False}
# What the original's MLPs saw of Humanoid-v2 (376 entries): everything but the contact forces, which
# mujoco-py 2 left at zero (openai/gym#1541): qpos[2:], qvel, cinert, cvel, qfrc_actuator (v5: 270)
HUMANOID_ORIGINAL_KWARGS = {"include_cfrc_ext_in_observation": False}


# ---- quaternions -----------------------------------------------------------------------------------
def _stack(xs, like):
    return torch.stack(xs, -1) if isinstance(like, torch.Tensor) else np.stack(xs, -1)


def quat_to_matrix(q):
    """Unit quaternion(s) (..., 4) = (w, x, y, z) -> row-major rotation matrices (..., 9), body to world
    (the original's ``quat2rot``, normalising first). numpy or torch."""
    n = (q ** 2).sum(-1, keepdims=True) ** 0.5 if not isinstance(q, torch.Tensor) else q.norm(dim=-1, keepdim=True)
    q = q / n
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                   2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                   2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], q)


def matrix_to_quat(R) -> np.ndarray:
    """Rotation matrices (..., 3, 3) (or row-major (..., 9)) -> unit quaternions (..., 4), w >= 0
    (Bar-Itzhack: the top eigenvector of a symmetric 4x4 matrix; exact for rotations, numpy)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-1] == 9:
        R = R.reshape(R.shape[:-1] + (3, 3))
    r = lambda i, j: R[..., i, j]  # noqa: E731
    K = np.stack([
        np.stack([r(0, 0) - r(1, 1) - r(2, 2), r(1, 0) + r(0, 1), r(2, 0) + r(0, 2), r(2, 1) - r(1, 2)], -1),
        np.stack([r(1, 0) + r(0, 1), r(1, 1) - r(0, 0) - r(2, 2), r(2, 1) + r(1, 2), r(0, 2) - r(2, 0)], -1),
        np.stack([r(2, 0) + r(0, 2), r(2, 1) + r(1, 2), r(2, 2) - r(0, 0) - r(1, 1), r(1, 0) - r(0, 1)], -1),
        np.stack([r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1), r(0, 0) + r(1, 1) + r(2, 2)], -1),
    ], -2) / 3.0
    _, vecs = np.linalg.eigh(K)
    xyzw = vecs[..., :, -1]
    q = np.concatenate([xyzw[..., 3:], xyzw[..., :3]], -1)
    return np.where(q[..., :1] < 0, -q, q)


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product of quaternions (..., 4) (w, x, y, z)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


def _blockdiag3(m2: torch.Tensor) -> torch.Tensor:
    out = torch.eye(3, dtype=_DT)
    out[:2, :2] = m2
    return out


# ---- the spec ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    """One block of the state (or action) layout: ``src`` positions of the source vector (the base
    vector for states, see :attr:`EnvSymmetry.base_names`; the env action for actions), what they are,
    the rep they carry and its label for the tables."""
    src: tuple[int, ...]
    meaning: str
    rep: Rep
    label: str


@dataclass(frozen=True, eq=False)
class EnvSymmetry:
    """A MuJoCo env's symmetry: group, reps, feature map and action layout (see the module docstring).

    Attributes: ``env_id``, ``variant``, ``group``, ``state_rep``, ``action_rep``, ``middle_rep``,
    ``action_std_rep`` (all bound to ``group``), ``env_kwargs``, ``obs_dim`` (raw observation size with
    ``env_kwargs``), ``state_dim``, ``action_dim``, ``excluded_qpos`` (root coordinates left out of the
    observation), ``state_rows`` / ``action_rows`` (the layout tables), ``exact`` (generator name ->
    whether it is an exact symmetry of the v5 dynamics), ``original_kwargs`` / ``original_obs_dim`` (the
    ``gymnasium.make`` options giving what the original's MLP networks saw, and its size: ``env_kwargs``
    except on Humanoid, whose MLPs saw cinert, cvel and qfrc_actuator too), ``notes``.
    """
    env_id: str
    variant: str
    group: Group
    state_rows: tuple[Row, ...]
    action_rows: tuple[Row, ...]
    middle_rep: Rep
    action_std_rep: Rep
    env_kwargs: dict
    obs_dim: int
    full_obs_dim: int
    excluded_qpos: int
    generator_names: tuple[str, ...]
    exact: dict
    root: str = "none"                 # "none", "quat" (quaternion kept in the features), "matrix"
    root_maps: Callable | None = None  # g -> (W, D) 3x3: the root rotation M maps to W M D
    original_kwargs: dict | None = None  # the original's MLP observation (None: env_kwargs)
    original_obs_dim: int | None = None
    notes: str = ""
    state_rep: Rep = field(init=False)
    action_rep: Rep = field(init=False)
    _state_index: np.ndarray = field(init=False, repr=False)
    _action_index: np.ndarray = field(init=False, repr=False)
    _action_inverse: np.ndarray = field(init=False, repr=False)
    _torch_index: dict = field(init=False, repr=False)

    def __post_init__(self):
        if self.original_kwargs is None:
            object.__setattr__(self, "original_kwargs", dict(self.env_kwargs))
            object.__setattr__(self, "original_obs_dim", self.obs_dim)
        G = self.group
        srep = _sum([r.rep for r in self.state_rows], G)
        arep = _sum([r.rep for r in self.action_rows], G)
        sidx = np.concatenate([np.asarray(r.src, dtype=np.int64) for r in self.state_rows])
        aidx = np.concatenate([np.asarray(r.src, dtype=np.int64) for r in self.action_rows])
        base = self.obs_dim + (5 if self.root == "matrix" else 0)
        if sorted(sidx.tolist()) != list(range(base)) or srep.size() != len(sidx):
            raise ValueError(f"{self.env_id}: the state rows must use every base coordinate once")
        if sorted(aidx.tolist()) != list(range(len(aidx))) or arep.size() != len(aidx):
            raise ValueError(f"{self.env_id}: the action rows must use every action once")
        for r in self.state_rows + self.action_rows:
            if r.rep.size() != len(r.src):
                raise ValueError(f"{self.env_id}: row {r.meaning!r} has {len(r.src)} entries, rep {r.label} "
                                 f"has size {r.rep.size()}")
        for rep in (self.middle_rep, self.action_std_rep):
            if rep.G != G:
                raise ValueError(f"{self.env_id}: rep {rep!r} is not bound to {G!r}")
        if self.action_std_rep.size() != len(aidx):
            raise ValueError(f"{self.env_id}: action_std_rep has the wrong size")
        object.__setattr__(self, "state_rep", srep)
        object.__setattr__(self, "action_rep", arep)
        object.__setattr__(self, "_state_index", sidx)
        object.__setattr__(self, "_action_index", aidx)
        object.__setattr__(self, "_action_inverse", np.argsort(aidx))
        object.__setattr__(self, "_torch_index", {})
        object.__setattr__(self, "_identity", {n: np.array_equal(getattr(self, n), np.arange(len(getattr(self, n))))
                                               for n in ("_state_index", "_action_index", "_action_inverse")})

    def _index(self, name: str, like):
        """The index array ``name`` for numpy, or as a (cached) LongTensor on ``like``'s device."""
        arr = getattr(self, name)
        if not isinstance(like, torch.Tensor):
            return arr
        key = (name, like.device)
        t = self._torch_index.get(key)
        if t is None:
            t = self._torch_index[key] = torch.as_tensor(arr, device=like.device)
        return t

    def _take(self, name: str, x):
        """``x[..., index]`` for the index array ``name``; a torch tensor in the identity layout is
        returned as is (acting at batch 1 pays for every copy)."""
        if not isinstance(x, torch.Tensor):
            return x[..., getattr(self, name)]
        if self._identity[name]:
            return x
        return x.index_select(-1, self._index(name, x))

    # ---- sizes ----
    @property
    def state_dim(self) -> int:
        return int(self.state_rep.size())

    @property
    def action_dim(self) -> int:
        return int(self.action_rep.size())

    @property
    def state_index(self) -> np.ndarray:
        """Feature i is base coordinate ``state_index[i]`` (the base vector is the observation, with
        the quaternion replaced by the 9 rotation-matrix entries for Humanoid)."""
        return self._state_index.copy()

    @property
    def action_index(self) -> np.ndarray:
        """Rep action j is env action ``action_index[j]``."""
        return self._action_index.copy()

    # ---- features ----
    def features(self, obs):
        """State features (..., state_dim) from raw v5 observations (..., obs_dim) (or the env's
        default full observation, whose first obs_dim entries are these). numpy in -> numpy out,
        torch in -> torch out (same dtype for floating inputs; where the layout is the observation's own,
        a view of it)."""
        is_t = isinstance(obs, torch.Tensor)
        x = obs if is_t else np.asarray(obs)
        if not (x.dtype.is_floating_point if is_t else np.issubdtype(x.dtype, np.floating)):
            x = x.to(_DT) if is_t else x.astype(np.float64)
        n = x.shape[-1] if x.ndim else 0
        if n not in (self.obs_dim, self.full_obs_dim, self.original_obs_dim):
            also = (f", {self.original_obs_dim} (gymnasium.make({self.env_id!r}, **{self.original_kwargs}))"
                    if self.original_obs_dim not in (None, self.obs_dim, self.full_obs_dim) else "")
            raise ValueError(f"{self.env_id}: observations must have {self.obs_dim} entries (gymnasium.make("
                             f"{self.env_id!r}, **{self.env_kwargs})){also} or {self.full_obs_dim} (default), "
                             f"got shape {tuple(x.shape)}")
        x = x[..., :self.obs_dim]
        if self.root == "matrix":
            cat = torch.cat if is_t else np.concatenate
            x = cat([x[..., :1], quat_to_matrix(x[..., 1:5]), x[..., 5:]], -1)
        return self._take("_state_index", x)

    def obs_from_features(self, f):
        """Inverse of :meth:`features` (the quaternion is returned with w >= 0; q and -q are the same
        orientation). numpy or torch (computed in float64 numpy)."""
        is_t = isinstance(f, torch.Tensor)
        x = f.detach().cpu().numpy() if is_t else np.asarray(f)
        x = x.astype(np.float64)
        if x.shape[-1] != self.state_dim:
            raise ValueError(f"{self.env_id}: features must have {self.state_dim} entries, got {x.shape}")
        base = np.empty(x.shape, dtype=np.float64)
        base[..., self._state_index] = x
        if self.root == "matrix":
            base = np.concatenate([base[..., :1], matrix_to_quat(base[..., 1:10]), base[..., 10:]], -1)
        return torch.as_tensor(base, dtype=f.dtype if f.dtype.is_floating_point else _DT) if is_t else base

    # ---- actions ----
    def actions_from_env(self, a):
        """Env action order -> the rep's action layout (``a[..., action_index]``). numpy or torch."""
        return self._take("_action_index", a)

    def actions_to_env(self, a):
        """The rep's action layout -> env action order. numpy or torch."""
        return self._take("_action_inverse", a)

    # ---- group elements and their action on raw states ----
    def check_elements(self, rotations: int = 3, seed: int = 0) -> list[tuple[str, torch.Tensor]]:
        """The elements the checker uses: every discrete generator (named), and for a group with a
        Lie algebra ``rotations`` rotations expm(theta A) at angles drawn uniformly from (-pi, pi]."""
        G = self.group
        out = [(name, G.discrete_generators[i]) for i, name in enumerate(self.generator_names)]
        if G.lie_algebra.shape[0]:
            rng = np.random.default_rng(seed)
            for th in rng.uniform(-np.pi, np.pi, size=rotations):
                out.append((f"rot_z({th:+.2f})", torch.linalg.matrix_exp(float(th) * G.lie_algebra[0])))
        return out

    def transform_obs(self, obs, g) -> np.ndarray:
        """The raw state (..., obs_dim), numpy, moved by the group element g: every coordinate through
        ``state_rep.rho(g)`` on the features, except the root quaternion, which is moved by quaternion
        algebra from ``root_maps(g)`` = (W, D), M -> W M D (so that rho(g) f(s) = f(T s) checks the
        quaternion -> feature map)."""
        obs = np.asarray(obs, dtype=np.float64)[..., :self.obs_dim]
        rho = self.state_rep.rho(torch.as_tensor(g, dtype=_DT)).numpy()
        out = self.obs_from_features(self.features(obs) @ rho.T)
        if self.root != "none" and self.root_maps is not None:
            W, D = (np.asarray(m, dtype=np.float64) for m in self.root_maps(torch.as_tensor(g, dtype=_DT)))
            if np.linalg.det(W) < 0:
                W, D = -W, -D
            q = quat_mul(quat_mul(matrix_to_quat(W), obs[..., 1:5]), matrix_to_quat(D))
            out[..., 1:5] = q
        return out

    def transform_actions(self, a_env, g) -> np.ndarray:
        """Env-order actions moved by g (``action_rep.rho(g)`` in the rep's layout)."""
        rho = self.action_rep.rho(torch.as_tensor(g, dtype=_DT)).numpy()
        return self.actions_to_env(self.actions_from_env(np.asarray(a_env, dtype=np.float64)) @ rho.T)

    # ---- docs ----
    def layout_table(self) -> str:
        """The state and action layout tables (feature index -> source -> meaning -> rep)."""
        return _table(self)

    def __repr__(self) -> str:
        return (f"EnvSymmetry({self.env_id!r}, variant={self.variant!r}, group={self.group!r}, "
                f"state {self.state_dim}, action {self.action_dim})")


def _sum(reps: Sequence[Rep], G: Group) -> Rep:
    out = Rep([], None, G)
    for r in reps:
        out = out + r
    return out


def _table(sym: EnvSymmetry) -> str:
    names = _base_names(sym)
    src = "index of the raw v5 observation" + ("; Mij = rotation-matrix entry from obs 1-4"
                                                if sym.root == "matrix" else "")
    lines = [f"State features ({sym.variant}, group {sym.group!r}; source = {src}):", "",
             "  feature  source           meaning                                    rep",
             "  -------  ---------------  -----------------------------------------  ------------"]
    i = 0
    for r in sym.state_rows:
        idx = f"{i}" if len(r.src) == 1 else f"{i}-{i + len(r.src) - 1}"
        src = ",".join(names[s] for s in r.src) if len(r.src) <= 4 else f"{names[r.src[0]]}..{names[r.src[-1]]}"
        lines.append(f"  {idx:<7}  {src:<15}  {r.meaning:<41}  {r.label}")
        i += len(r.src)
    lines += ["", "Actions (rep layout; source = env action index):", "",
              "  action   source           meaning                                    rep",
              "  -------  ---------------  -----------------------------------------  ------------"]
    i = 0
    for r in sym.action_rows:
        idx = f"{i}" if len(r.src) == 1 else f"{i}-{i + len(r.src) - 1}"
        lines.append(f"  {idx:<7}  {','.join(str(s) for s in r.src):<15}  {r.meaning:<41}  {r.label}")
        i += len(r.src)
    lines += ["", f"middle_rep: {_rep_label(sym.middle_rep)}; action_std_rep: {_rep_label(sym.action_std_rep)}"]
    return "\n".join(lines)


def _base_names(sym: EnvSymmetry) -> list[str]:
    if sym.root != "matrix":
        return [str(i) for i in range(sym.obs_dim)]
    return ["0"] + [f"M{i}{j}" for i in range(3) for j in range(3)] + [str(i) for i in range(5, sym.obs_dim)]


def _rep_label(rep: Rep) -> str:
    counts: dict = {}
    for a, _ in rep._layout()[0]:
        counts[repr(a)] = counts.get(repr(a), 0) + 1
    return " + ".join(f"{n}*{k}" if n > 1 else k for k, n in counts.items())


# ---- groups --------------------------------------------------------------------------------------
def ant_z4_group() -> Group:
    """Z4 (rotate the Ant 90 degrees about z, legs relabelled 1 -> 2 -> 3 -> 4 -> 1) on R^10 = hips (4,
    cyclic: new h_j = old h_(j-1)) + ankles (4, signed cyclic: new a1 = a4, a2 = -a1, a3 = a2,
    a4 = -a3, because legs 1, 4 have ankle range [30, 70] deg and legs 2, 3 [-70, -30]) + the xy plane
    (2, rotation by +90 degrees), declared as three invariant blocks."""
    g = torch.zeros(10, 10, dtype=_DT)
    g[:4, :4] = torch.roll(torch.eye(4, dtype=_DT), 1, dims=0)
    g[4, 7], g[5, 4], g[6, 5], g[7, 6] = 1.0, -1.0, 1.0, -1.0
    g[8:, 8:] = torch.tensor([[0.0, -1.0], [1.0, 0.0]], dtype=_DT)
    return Group.from_generators(discrete=g[None], name="Z4(Ant)", blocks=[4, 4, 2])


def humanoid_o2_group() -> Group:
    """O(2) about the world z axis, for the Humanoid, on R^5 = world R^3 (rotation about z; the
    reflection y -> -y) + a left/right swap block R^2 (swapped by the reflection). Lie algebra: the
    rotation generator in the xy plane; discrete generator: diag(1, -1, 1) (+) [[0, 1], [1, 0]].
    ``BlockV(G, 0)`` is the world vector, ``BlockV(G, 1)`` a left/right pair, and the pseudoscalar is
    sign(det) of the world block (``Atom(G, (Prim("P", 0, 3),))``)."""
    A = torch.zeros(1, 5, 5, dtype=_DT)
    A[0, 0, 1], A[0, 1, 0] = -1.0, 1.0
    F = torch.zeros(1, 5, 5, dtype=_DT)
    F[0, 0, 0], F[0, 1, 1], F[0, 2, 2] = 1.0, -1.0, 1.0
    F[0, 3, 4] = F[0, 4, 3] = 1.0
    return Group.from_generators(discrete=F, lie_algebra=A, name="O(2)z(Humanoid)", blocks=[3, 2])


def _z2_reps(G: Group):
    return Scalar(G), PseudoScalar(G), V(G)


def _mirror_middle(G: Group) -> Rep:
    """The original's middle_rep for Hopper, HalfCheetah and Swimmer: 126*T(0) + 55*T(1) + 5*T(2) of Z(2)."""
    return 126 * Scalar(G) + 55 * V(G) + 5 * T(2, 0, G)


def _rows(spec) -> tuple[Row, ...]:
    return tuple(Row(tuple(src) if isinstance(src, (tuple, list)) else (src,), meaning, rep, label)
                 for src, meaning, rep, label in spec)


# ---- the six envs ----------------------------------------------------------------------------------
def hopper(variant: str = "verified") -> EnvSymmetry:
    """Hopper-v5: Z(2), the front/back mirror x -> -x (angles and x-velocities are pseudoscalars).

    Both variants are the original's (``Hopper-v2``): state ``T(0)+4*P+(P+T(0))+4*P``, actions
    ``3*P``, log-std ``3*T(0)`` (a std is invariant under the mirror), middle
    ``126*T(0)+55*T(1)+5*T(2)``. Features = the observation (identity transform).

    Soft symmetry: the mirrored hopper is not the hopper (the foot points forward, the joint ranges
    [-150, 0] deg of thigh and leg are not symmetric about 0), so a mirrored state is often outside the
    joint limits. Measured one-step error (30 states, seed 0): median 0.84, max 2.0.
    """
    G = Z(2)
    S, P, _ = _z2_reps(G)
    state = _rows([
        (0, "z (torso height)", S, "S"), (1, "torso angle", P, "P"), (2, "thigh angle", P, "P"),
        (3, "leg angle", P, "P"), (4, "foot angle", P, "P"), (5, "vx", P, "P"), (6, "vz", S, "S"),
        (7, "torso angular velocity", P, "P"), (8, "thigh angular velocity", P, "P"),
        (9, "leg angular velocity", P, "P"), (10, "foot angular velocity", P, "P")])
    action = _rows([(0, "thigh", P, "P"), (1, "leg", P, "P"), (2, "foot", P, "P")])
    return EnvSymmetry("Hopper-v5", variant, G, state, action, _mirror_middle(G), 3 * S, {}, 11, 11, 1,
                       ("mirror_x",), {"mirror_x": False})


def half_cheetah(variant: str = "verified") -> EnvSymmetry:
    """HalfCheetah-v5: Z(2), the front/back mirror x -> -x with pseudoscalar angles (no leg swap).

    Both variants are the original's (``HalfCheetah-v2``): state ``T(0)+8*P+T(0)+7*P``, actions
    ``6*P``, log-std ``6*T(0)``, middle ``126*T(0)+55*T(1)+5*T(2)``. (The original also has a
    commented-out walker-like back/front leg swap, ``halfcheetah_rep2``, not used.)

    Soft symmetry: the back and front legs differ (lengths, joint ranges, e.g. bthigh [-0.52, 1.05],
    fthigh [-1, 0.7] rad). Measured one-step error (30 states, seed 0): median 0.26, max 1.3.
    """
    G = Z(2)
    S, P, _ = _z2_reps(G)
    joints = ["back thigh", "back shin", "back foot", "front thigh", "front shin", "front foot"]
    state = _rows([(0, "z (torso height)", S, "S"), (1, "torso angle", P, "P")]
                  + [(2 + i, f"{j} angle", P, "P") for i, j in enumerate(joints)]
                  + [(8, "vx", P, "P"), (9, "vz", S, "S"), (10, "torso angular velocity", P, "P")]
                  + [(11 + i, f"{j} angular velocity", P, "P") for i, j in enumerate(joints)])
    action = _rows([(i, j, P, "P") for i, j in enumerate(joints)])
    return EnvSymmetry("HalfCheetah-v5", variant, G, state, action, _mirror_middle(G), 6 * S, {}, 17, 17, 1,
                       ("mirror_x",), {"mirror_x": False})


def walker2d(variant: str = "verified") -> EnvSymmetry:
    """Walker2d-v5: Z(2), the left/right leg swap.

    Both variants are the original's (``Walker2d-v2``): features = ``walker_state_transform`` (each
    right/left joint pair adjacent), state ``2*T(0)+3*T(1)+3*T(0)+3*T(1)`` (T(1) of Z(2) = the swap of a
    pair), actions ``3*T(1)`` in the layout (right thigh, left thigh, right leg, left leg, right foot,
    left foot), log-std = the action rep (the code's default), middle ``136*T(0)+60*T(1)``.

    Exact in v5 (both feet have friction 1.9; in v2-v4 the right foot had 0.9): measured one-step error
    (30 states, seed 0) median 8e-16, max 6e-15.
    """
    G = Z(2)
    S, _, Vs = _z2_reps(G)
    state = _rows([(0, "z (torso height)", S, "S"), (1, "torso angle", S, "S"),
                   ((2, 5), "thigh angle (right, left)", Vs, "V (swap)"),
                   ((3, 6), "leg angle (right, left)", Vs, "V (swap)"),
                   ((4, 7), "foot angle (right, left)", Vs, "V (swap)"),
                   (8, "vx", S, "S"), (9, "vz", S, "S"), (10, "torso angular velocity", S, "S"),
                   ((11, 14), "thigh angular velocity (right, left)", Vs, "V (swap)"),
                   ((12, 15), "leg angular velocity (right, left)", Vs, "V (swap)"),
                   ((13, 16), "foot angular velocity (right, left)", Vs, "V (swap)")])
    action = _rows([((0, 3), "thigh (right, left)", Vs, "V (swap)"), ((1, 4), "leg (right, left)", Vs, "V (swap)"),
                    ((2, 5), "foot (right, left)", Vs, "V (swap)")])
    return EnvSymmetry("Walker2d-v5", variant, G, state, action, 136 * S + 60 * Vs, 3 * Vs, {}, 17, 17, 1,
                       ("swap_legs",), {"swap_legs": True})


def swimmer(variant: str = "verified") -> EnvSymmetry:
    """Swimmer-v5: Z(2), the mirror y -> -y (angles, vy and angular velocities flip; vx does not).

    ``paper`` (``Swimmer-v2``): state ``P+P+P+2*T(0)+P+P+P`` -- vx *and vy* invariant --, actions
    ``2*P``, log-std ``2*T(0)``, middle ``126*T(0)+55*T(1)+5*T(2)``; features = the observation.
    ``verified``: the same with vy a pseudoscalar (state ``3*P+T(0)+4*P``).

    Measured one-step error (30 states, seed 0): verified median 2e-16, max 2e-15 (exact); paper median
    0.17, max 0.51 (vy is not invariant under the mirror). The front/back joint swap (a second Z(2) the
    original meant to add) is soft (median ~0.25) and not included.
    """
    G = Z(2)
    S, P, _ = _z2_reps(G)
    vy = (S, "S (original: vy invariant)") if variant == "paper" else (P, "P")
    state = _rows([(0, "body rotation angle", P, "P"), (1, "joint 1 angle", P, "P"), (2, "joint 2 angle", P, "P"),
                   (3, "vx", S, "S"), (4, "vy", vy[0], vy[1]), (5, "body angular velocity", P, "P"),
                   (6, "joint 1 angular velocity", P, "P"), (7, "joint 2 angular velocity", P, "P")])
    action = _rows([(0, "joint 1 torque", P, "P"), (1, "joint 2 torque", P, "P")])
    return EnvSymmetry("Swimmer-v5", variant, G, state, action, _mirror_middle(G), 2 * S, {}, 8, 8, 2,
                       ("mirror_y",), {"mirror_y": variant == "verified"})


def ant(variant: str = "verified") -> EnvSymmetry:
    """Ant-v5: Z(4), rotating the robot by 90 degrees about z (legs 1 -> 2 -> 3 -> 4 -> 1).

    Observation (``include_cfrc_ext_in_observation=False``, 27): 0 z, 1-4 quaternion (w, x, y, z),
    5-12 hip_1, ankle_1, ..., hip_4, ankle_4, 13-15 world-frame velocity, 16-18 body-frame angular
    velocity, 19-26 joint velocities. Legs: 1 at (+x, +y), 2 (-x, +y), 3 (-x, -y), 4 (+x, -y). Env
    action order: hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3. Features (both
    variants) = the original's ``ant_state_transform2`` (the quaternion is kept, legs grouped).

    ``paper`` (``Ant-v2``): group ``Z(4)``, state ``T(0)+4*T(0)+2*T(1)+6*T(0)+2*T(1)`` (a pure cyclic
    leg permutation, root untouched), actions ``2*T(1)`` in the layout (hip_4, hip_1, hip_2, hip_3,
    ankle_4, ankle_1, ankle_2, ankle_3) (``ant_action_transform2``), log-std = the action rep, middle
    ``136*T(0)+30*T(1)``. The code's commented-out SO(2) entry with a rotation-matrix state is not used.

    ``verified``: group :func:`ant_z4_group` (hips cyclic, ankles signed cyclic, xy plane rotated by
    90 degrees); the root turns with the robot (the body frame is relabelled with the legs, so the
    orientation is conjugated, M -> Rz M Rz^T: (qx, qy) rotate, qw and qz are invariant), the world
    velocity and body angular velocity rotate in their xy planes; actions in leg order 1-4 (hips,
    then ankles); log-std: hips and ankles both by the unsigned leg permutation; middle
    ``136*T(0)+30*hips`` (the leg permutation block is Z(4)'s regular rep, as Z(4)'s T(1) was).

    Measured one-step error (30 states, seed 0): verified median 2e-16, max 2e-15 (exact);
    paper median 3.0, max 5.3.
    """
    if variant == "paper":
        G = Z(4)
        S, Vl = Scalar(G), V(G)
        hips, ank, plane = (Vl, "V (legs 1-4, cyclic)"), (Vl, "V (legs 1-4, cyclic)"), None
        root = [(1, "qw", S, "S"), (2, "qx", S, "S"), (3, "qy", S, "S"), (4, "qz", S, "S")]
        vel = [(13, "vx (world)", S, "S"), (14, "vy (world)", S, "S"), (15, "vz", S, "S"),
               (16, "wx (body)", S, "S"), (17, "wy (body)", S, "S"), (18, "wz (body)", S, "S")]
        action = _rows([((0, 2, 4, 6), "hips (legs 4, 1, 2, 3)", Vl, "V (cyclic)"),
                        ((1, 3, 5, 7), "ankles (legs 4, 1, 2, 3)", Vl, "V (cyclic)")])
        middle, std = 136 * S + 30 * Vl, 2 * Vl
        maps = lambda g: (torch.eye(3, dtype=_DT), torch.eye(3, dtype=_DT))  # noqa: E731
    else:
        G = ant_z4_group()
        S, H, K, Pl = Scalar(G), BlockV(G, 0), BlockV(G, 1), BlockV(G, 2)
        hips, ank = (H, "hips (cyclic)"), (K, "ankles (signed cyclic)")
        root = [(1, "qw", S, "S"), ((2, 3), "(qx, qy)", Pl, "plane (rot 90)"), (4, "qz", S, "S")]
        vel = [((13, 14), "(vx, vy) (world)", Pl, "plane (rot 90)"), (15, "vz", S, "S"),
               ((16, 17), "(wx, wy) (body)", Pl, "plane (rot 90)"), (18, "wz (body)", S, "S")]
        action = _rows([((2, 4, 6, 0), "hips (legs 1-4)", H, "hips (cyclic)"),
                        ((3, 5, 7, 1), "ankles (legs 1-4)", K, "ankles (signed cyclic)")])
        middle, std = 136 * S + 30 * H, 2 * H

        def maps(g):
            W = _blockdiag3(g[8:10, 8:10])
            return W, W.T
    state = _rows([(0, "z (torso height)", S, "S")] + root
                  + [((5, 7, 9, 11), "hip angles (legs 1-4)", hips[0], hips[1]),
                     ((6, 8, 10, 12), "ankle angles (legs 1-4)", ank[0], ank[1])] + vel
                  + [((19, 21, 23, 25), "hip angular velocities (legs 1-4)", hips[0], hips[1]),
                     ((20, 22, 24, 26), "ankle angular velocities (legs 1-4)", ank[0], ank[1])])
    return EnvSymmetry("Ant-v5", variant, G, state, action, middle, std, dict(ANT_KWARGS), 27, 105, 2,
                       ("rot90",), {"rot90": variant == "verified"}, root="quat", root_maps=maps)


_HUMANOID_PAIRS = [  # (name, base index right, base index left) in the 50-dim base vector
    ("hip_x", 13, 17), ("hip_z", 14, 18), ("hip_y", 15, 19), ("knee", 16, 20),
    ("shoulder1", 21, 24), ("shoulder2", 22, 25), ("elbow", 23, 26)]
# env action indices of the pairs (the first three actions are abdomen_y, abdomen_z, abdomen_x)
_HUMANOID_ACTION_PAIRS = [(3, 7), (4, 8), (5, 9), (6, 10), (11, 14), (12, 15), (13, 16)]


def humanoid(variant: str = "verified") -> EnvSymmetry:
    """Humanoid-v5 on the original's 50-dim state (root quaternion -> 3x3 rotation matrix).

    Observation (the four ``include_*_in_observation=False``, 45): 0 z, 1-4 quaternion, 5-21 joints
    (abdomen_z, abdomen_y, abdomen_x, right hip x/z/y, right knee, left hip x/z/y, left knee, right
    shoulder1/shoulder2/elbow, left shoulder1/shoulder2/elbow), 22-24 world velocity, 25-27 body angular
    velocity, 28-44 joint velocities. Env actions: abdomen_y, abdomen_z, abdomen_x, then the other 14
    in observation order. Features (both variants) = the original's ``humanoid_state_transform``
    followed by ``humanoid_state_perm`` (z, M row-major, abdomen, right/left pairs adjacent, velocities,
    the same for the joint velocities); actions in ``humanoid_action_perm`` layout.

    ``paper`` (``Humanoid-v2``, the live entry): ``Z(2)``, state
    ``s+matrix3+s+s+P+legarmrep+vector3+pseodovector3+s+s+P+legarmrep`` with ``vector3 = T(1)+T(0)``,
    ``matrix3 = vector3**2``, ``legarmrep = P*T(1)+3*T(1)+P*T(1)+2*T(1)``, actions ``2*s+P+legarmrep``,
    log-std = the action rep (the code's default: the P entries flip log-stds), middle
    ``136*T(0)+60*T(1)``. T(1) of Z(2) swaps two coordinates, so vector3 swaps world x and y and
    matrix3 = F M F^T with F swapping x and y on both sides: a reflection in the diagonal plane, which
    is not the humanoid's left/right (body y) mirror; the joint signs are also off (abdomen_z, hip_x,
    shoulder2). The paper-era commented-out SO(2) entry is not used.

    ``verified``: :func:`humanoid_o2_group`, O(2) about world z. A rotation Rz maps M -> Rz M (world
    side only; the rows of M are a vector, ``V (x) (S + P + S)`` row-major), rotates the world velocity
    and leaves the body angular velocity and the joints unchanged. The reflection F = diag(1, -1, 1)
    maps M -> F M F (quaternion (w, -x, y, -z)), v -> F v, the body angular velocity (a pseudovector)
    -> (-wx, wy, -wz), and the joints by their axes in humanoid.xml: abdomen z/y/x -> -, +, -; right
    and left hip_x, hip_z, hip_y, knee, elbow swap; shoulder1 and shoulder2 swap with a sign flip.
    Log-std: abdomen invariant, pairs swap (no signs). Middle
    ``136*T(0) + 20*P + 20*V + 20*pair`` (256).

    Measured one-step error (30 states, seed 0): verified mirror median 6.9e-3, max 1.8e-2 (the model
    has two left/right differences: right_hip_y armature 0.008 vs 0.01, left_knee stiffness 0 vs 1;
    equalised, median 3e-7, max 7e-4, the rest from the PGS solver's constraint order); rotations
    median 2e-15 (most sampled states are not in contact), max 1.4e-2 with the default pyramidal
    friction cone, whose edges are fixed to the world axes (max 4e-15 with ``--cone elliptic``); paper
    median 0.61, max 1.2.
    """
    if variant == "paper":
        G = Z(2)
        S, P, Vs = _z2_reps(G)
        vec3 = Vs + S
        mat_rep, mat_label = vec3 ** 2, "matrix3 = (V+S)**2 (x<->y both sides)"
        abd = [(10, "abdomen_z angle", S, "S"), (11, "abdomen_y angle", S, "S"), (12, "abdomen_x angle", P, "P")]
        signed = {"hip_x", "shoulder1"}
        pair, spair, pl, spl = Vs, P * Vs, "V (swap)", "P*V (swap, negate)"
        vel = [((27, 28, 29), "world velocity (vx, vy, vz)", vec3, "vector3 = V+S (vx<->vy)"),
               ((30, 31, 32), "body angular velocity", P * vec3, "P*vector3")]
        abdv = [(33, "abdomen_z velocity", S, "S"), (34, "abdomen_y velocity", S, "S"),
                (35, "abdomen_x velocity", P, "P")]
        act_abd = [(0, "abdomen_y", S, "S"), (1, "abdomen_z", S, "S"), (2, "abdomen_x", P, "P")]
        middle, std = 136 * S + 60 * Vs, None

        def maps(g):
            W = _blockdiag3(g)
            return W, W.T
    else:
        G = humanoid_o2_group()
        S, W3, B = Scalar(G), BlockV(G, 0), BlockV(G, 1)
        P = Atom(G, (Prim("P", 0, 3),))
        mat_rep, mat_label = W3 * (S + P + S), "V (x) (S+P+S): Rz M / F M F"
        abd = [(10, "abdomen_z angle", P, "P"), (11, "abdomen_y angle", S, "S"), (12, "abdomen_x angle", P, "P")]
        signed = {"shoulder1", "shoulder2"}
        pair, spair, pl, spl = B, P * B, "pair (swap)", "P*pair (swap, negate)"
        vel = [((27, 28, 29), "world velocity (vx, vy, vz)", W3, "V"),
               (30, "body angular velocity wx", P, "P"), (31, "body angular velocity wy", S, "S"),
               (32, "body angular velocity wz", P, "P")]
        abdv = [(33, "abdomen_z velocity", P, "P"), (34, "abdomen_y velocity", S, "S"),
                (35, "abdomen_x velocity", P, "P")]
        act_abd = [(0, "abdomen_y", S, "S"), (1, "abdomen_z", P, "P"), (2, "abdomen_x", P, "P")]
        middle = 136 * S + 20 * P + 20 * W3 + 20 * B
        std = 3 * S + 7 * B

        def maps(g):
            Wm = g[:3, :3]
            d = float(torch.sign(torch.linalg.det(Wm)))
            return Wm, torch.diag(torch.tensor([1.0, d, 1.0], dtype=_DT))
    joints = [((r, l), f"{n} angle (right, left)", spair if n in signed else pair, spl if n in signed else pl)
              for n, r, l in _HUMANOID_PAIRS]
    jvels = [((r + 23, l + 23), f"{n} velocity (right, left)", spair if n in signed else pair,
              spl if n in signed else pl) for n, r, l in _HUMANOID_PAIRS]
    state = _rows([(0, "z (torso height)", S, "S"), (tuple(range(1, 10)), "root rotation matrix M (row-major)",
                                                     mat_rep, mat_label)]
                  + abd + joints + vel + abdv + jvels)
    action = _rows(act_abd + [(ij, f"{n} (right, left)", spair if n in signed else pair,
                               spl if n in signed else pl)
                              for (n, _, _), ij in zip(_HUMANOID_PAIRS, _HUMANOID_ACTION_PAIRS)])
    if std is None:
        std = _sum([r.rep for r in action], G)
    names = ("mirror",) if variant == "paper" else ("mirror_y",)
    return EnvSymmetry("Humanoid-v5", variant, G, state, action, middle, std, dict(HUMANOID_KWARGS), 45, 348, 2,
                       names, {names[0]: False}, root="matrix", root_maps=maps,
                       original_kwargs=dict(HUMANOID_ORIGINAL_KWARGS), original_obs_dim=270)


_BUILDERS = {"Hopper-v5": hopper, "HalfCheetah-v5": half_cheetah, "Walker2d-v5": walker2d,
             "Swimmer-v5": swimmer, "Ant-v5": ant, "Humanoid-v5": humanoid}


def _canonical_env(env_id: str) -> str:
    if not isinstance(env_id, str):
        raise TypeError(f"env_id must be a string, got {type(env_id).__name__}")
    key = env_id.strip().lower()
    for e in ENVS:
        if key in (e.lower(), e.lower().split("-")[0]):
            return e
    raise ValueError(f"unknown env {env_id!r}; choose from {', '.join(ENVS)}")


@functools.lru_cache(maxsize=None)
def _get(env_id: str, variant: str) -> EnvSymmetry:
    return _BUILDERS[env_id](variant)


def get(env_id: str, variant: str = "verified") -> EnvSymmetry:
    """The symmetry of ``env_id`` (one of :data:`ENVS`; "Walker2d" works too) in ``variant``
    ("verified" or "paper"). Cached: repeated calls return the same object."""
    env = _canonical_env(env_id)
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    return _get(env, variant)


def all_symmetries() -> list[EnvSymmetry]:
    """Every (env, variant), in :data:`ENVS` x :data:`VARIANTS` order."""
    return [get(e, v) for e in ENVS for v in VARIANTS]


def _append_tables():
    for env, fn in _BUILDERS.items():
        if fn.__doc__ is None or "State features (" in fn.__doc__:
            continue
        tables = []
        ver, pap = fn("verified"), fn("paper")
        tables.append(ver.layout_table())
        if pap.layout_table().replace("(paper,", "(verified,") != ver.layout_table():
            tables.append(pap.layout_table())
        else:
            tables[0] = tables[0].replace("(verified,", "(both variants,")
        fn.__doc__ = fn.__doc__.rstrip() + "\n\n" + "\n\n".join("    " + t.replace("\n", "\n    ") for t in tables) + "\n"
        if __doc__ is not None:
            globals()["__doc__"] += f"\n{env}\n{'~' * len(env)}\n" + "\n\n".join(tables) + "\n"


_append_tables()
