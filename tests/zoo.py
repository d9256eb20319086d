"""The group and representation zoo shared by the tests (groups, reps, nn).

``GROUPS``: list of (id, group). ``PAPER``: dict name -> (group, rep_in, rep_out) for the paper's tasks
(inertia, pendulum, and ``mujoco_<Env>``: MuJoCo state -> action). ``MUJOCO[<Env>]`` = (group,
state_rep, action_rep) of ``rpp.rl.symmetries.get("<Env>-v5", "verified")`` (bound reps; the layouts,
the feature map from observations and the action order are in the library). The library's
representations are checked against the v5 simulators in tests/test_mujoco_symmetries.py and
tests/test_rl_symmetries.py (``python -m rpp.rl.symcheck ENV`` prints the one-step errors).
"""
from __future__ import annotations

import torch

from rpp.groups import (C, D, O, S, SL, SO, SO13, Z, BlockProduct, Cube, DkeR3, Group, O2eR3, O11, Parity, Reflection,
                        RubiksCube, Scaling, SO11p, SO2eR3, Sp, TimeReversal, Trivial, O13, ZksZnxZn)
from rpp.reps import PseudoScalar, Scalar, T, V
from rpp.rl import symmetries


def custom_group() -> Group:
    """A custom finite group from generators on R^3: rotation by 90 degrees about z, and the
    reflection (x, y, z) -> (x, -y, -z) (order 8)."""
    g1 = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    g2 = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    return Group.from_generators(discrete=torch.stack([g1, g2]), name="Custom(D4xZ2)")


def custom_lie_group() -> Group:
    """A custom continuous group: SO(2) rotations in the (x, y) plane of R^3 plus z -> -z."""
    A = torch.zeros(1, 3, 3)
    A[0, 0, 1], A[0, 1, 0] = -1.0, 1.0
    F = torch.diag(torch.tensor([1.0, 1.0, -1.0]))[None]
    return Group.from_generators(discrete=F, lie_algebra=A, name="Custom(SO2xZ2)")


def ant_group() -> Group:
    """Z4 (rotate the Ant 90 degrees about z) on R^10 = hips (4, cyclic) + ankles (4, signed cyclic)
    + the xy plane (2, rotation by 90 degrees), declared as three invariant blocks
    (``rpp.rl.symmetries.ant_z4_group``)."""
    return symmetries.ant_z4_group()


MIRROR = Reflection(1, name="Mirror")          # Z2 acting on R^1 by -1: PseudoScalar flips sign
SWAP = Z(2)                                     # Z2 acting on R^2 by swapping
Z2xZ2 = BlockProduct(MIRROR, SWAP)              # acts on R^3 = R^1 + R^2
Z2kZ2 = SWAP * SWAP                             # emlp's product: acts on R^4 = R^2 (x) R^2

GROUPS: list[tuple[str, Group]] = [
    ("O3", O(3)), ("SO3", SO(3)), ("SO2eR3", SO2eR3()), ("O2eR3", O2eR3()), ("SL3", SL(3)),
    ("Z4", Z(4)), ("S5", S(5)), ("D4", D(4)), ("SO2", SO(2)), ("O2", O(2)), ("SO13", SO13()),
    ("Lorentz", O13()), ("Z2xZ2", Z2xZ2), ("custom", custom_group()), ("custom_lie", custom_lie_group()),
    ("Trivial3", Trivial(3)), ("Ant_Z4", ant_group()), ("C6", C(6)),
    # emlp's other groups
    ("Z2kZ2", Z2kZ2), ("SO2xZ3", SO(2) * Z(3)), ("Sp2", Sp(2)), ("SO11p", SO11p()), ("O11", O11()),
    ("Scaling3", Scaling(3)), ("Cube", Cube()), ("RubiksCube", RubiksCube()), ("Z4sZ3xZ3", ZksZnxZn(4, 3)),
    ("D3eR3", DkeR3(3)), ("Parity", Parity()), ("TimeReversal", TimeReversal()),
]

# Groups on which the property tests skip the rank-2 reps (their 2304-dimensional matrices make the
# homomorphism checks slow without covering anything the smaller groups do not).
LARGE = {"RubiksCube", "Z4sZ3xZ3"}

# Small reps to run every property over (bound per group in the tests).
SMALL_REPS = {
    "V": V, "Vd": V.T, "T2": T(2), "T11": T(1, 1), "PV": PseudoScalar * V, "mix": Scalar + V + PseudoScalar + V * V.T,
}


def _mujoco():
    """The library's verified MuJoCo reps (rpp.rl.symmetries), keyed by the env name without "-v5"."""
    out = {}
    for env_id in symmetries.ENVS:
        sym = symmetries.get(env_id, "verified")
        out[env_id.split("-")[0]] = (sym.group, sym.state_rep, sym.action_rep)
    return out


MUJOCO = _mujoco()

PAPER = {
    "inertia": (O(3), 5 * Scalar + 5 * V, V ** 2),
    "pendulum": (O2eR3(), 4 * V, Scalar),
    **{f"mujoco_{k}": v for k, v in MUJOCO.items()},
}
