"""The group and representation zoo shared by the tests (groups, reps, nn).

``GROUPS``: list of (id, group). ``PAPER``: dict name -> (group, rep_in, rep_out) for the paper's tasks
(inertia, pendulum, MuJoCo state -> action layouts). MuJoCo reps use a contiguous *canonical* layout;
``MUJOCO_OBS_ORDER[name]`` gives the observation indices in that order (obs[..., order] has the rep's
layout). tests/test_mujoco_symmetries.py checks them against the v5 simulators: Walker2d's leg swap,
Swimmer's y-mirror and Ant's Z4 commute with one step to ~1e-16; Hopper's and HalfCheetah's mirrors
and Swimmer's joint swap are soft (median one-step error 0.8, 0.3, 0.25). Humanoid is not checked
in the simulator (its 50-dim state needs the quaternion -> matrix map of the experiment).
"""
from __future__ import annotations

import torch

from rpp.groups import (D, O, S, SL, SO, SO13, Z, Group, O2eR3, Reflection, SO2eR3, Trivial, O13)
from rpp.reps import BlockV, PseudoScalar, Scalar, T, V

_R90 = [[0.0, -1.0], [1.0, 0.0]]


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
    + the xy plane (2, rotation by 90 degrees), declared as three invariant blocks."""
    g = torch.zeros(10, 10)
    g[:4, :4] = torch.roll(torch.eye(4), 1, dims=0)
    ank = torch.zeros(4, 4)
    ank[0, 3], ank[1, 0], ank[2, 1], ank[3, 2] = 1.0, -1.0, 1.0, -1.0
    g[4:8, 4:8] = ank
    g[8:, 8:] = torch.tensor(_R90)
    return Group.from_generators(discrete=g[None], name="Z4(Ant)", blocks=[4, 4, 2])


MIRROR = Reflection(1, name="Mirror")          # Z2 acting on R^1 by -1: PseudoScalar flips sign
SWAP = Z(2)                                     # Z2 acting on R^2 by swapping
Z2xZ2 = MIRROR * SWAP                           # acts on R^3 = R^1 + R^2

GROUPS: list[tuple[str, Group]] = [
    ("O3", O(3)), ("SO3", SO(3)), ("SO2eR3", SO2eR3()), ("O2eR3", O2eR3()), ("SL3", SL(3)),
    ("Z4", Z(4)), ("S5", S(5)), ("D4", D(4)), ("SO2", SO(2)), ("O2", O(2)), ("SO13", SO13()),
    ("Lorentz", O13()), ("Z2xZ2", Z2xZ2), ("custom", custom_group()), ("custom_lie", custom_lie_group()),
    ("Trivial3", Trivial(3)), ("Ant_Z4", ant_group()),
]

# Small reps to run every property over (bound per group in the tests).
SMALL_REPS = {
    "V": V, "Vd": V.T, "T2": T(2), "T11": T(1, 1), "PV": PseudoScalar * V, "mix": Scalar + V + PseudoScalar + V * V.T,
}


def _mujoco():
    P, Sc = PseudoScalar(MIRROR), Scalar(MIRROR)
    out = {}
    # Hopper-v5 (11): z S, torso P, thigh/leg/foot P, vx P, vz S, torso ang vel P, 3 joint vels P
    out["Hopper"] = (MIRROR, Sc + 4 * P + P + Sc + P + 3 * P, 3 * P)
    # HalfCheetah-v5 (17): z S, torso P, 6 joints P, vx P, vz S, ang vel P, 6 joint vels P
    out["HalfCheetah"] = (MIRROR, Sc + 7 * P + P + Sc + P + 6 * P, 6 * P)
    # Walker2d-v5 (17) leg swap, canonical order: z, torso, vx, vz, ang vel, then (right, left) pairs
    out["Walker2d"] = (SWAP, 5 * Scalar(SWAP) + 6 * V(SWAP), 3 * V(SWAP))
    # Swimmer-v5 (8) under Z2 (mirror y -> -y) x Z2 (front/back joint swap): P_<-> (x) V_v on joint pairs
    G = Z2xZ2
    Pa, S0 = PseudoScalar(MIRROR).lift(G, 0), Scalar(G)
    PV = PseudoScalar(MIRROR) * V(SWAP)  # a rep of MIRROR x SWAP == G
    assert PV.G == G
    out["Swimmer"] = (G, Pa + PV + S0 + Pa + Pa + PV, PV)
    # Ant-v5 (27), canonical order: z, qw, qz, vz, wz (S) | (qx,qy), (vx,vy), (wx,wy) (plane) | hips, ankles, hip vels, ankle vels
    A = ant_group()
    hips, ank, plane = BlockV(A, 0), BlockV(A, 1), BlockV(A, 2)
    out["Ant"] = (A, 5 * Scalar(A) + 3 * plane + hips + ank + hips + ank, hips + ank)
    # Humanoid-v5 (50): z S, root rotation matrix (row-major), 17 joints S, world velocity V, 3 body ang
    # vel S, 17 joint vels S. A world rotation Rz maps the body-to-world matrix M to Rz M: its columns
    # are vectors, V (x) 3 Scalars in row-major order (rho = Rz (x) I). V (x) V (Rz M Rz^T, session 1's
    # version) also rotates the body frame, which is not a symmetry of the robot.
    H = SO2eR3()
    out["Humanoid"] = (H, Scalar(H) + V(H) * (3 * Scalar(H)) + 17 * Scalar(H) + V(H) + 3 * Scalar(H)
                       + 17 * Scalar(H), 17 * Scalar(H))
    return out


MUJOCO = _mujoco()
MUJOCO_OBS_ORDER = {
    "Hopper": list(range(11)), "HalfCheetah": list(range(17)),
    "Walker2d": [0, 1, 8, 9, 10, 2, 5, 3, 6, 4, 7, 11, 14, 12, 15, 13, 16],
    "Swimmer": list(range(8)),
    "Ant": [0, 1, 4, 15, 18, 2, 3, 13, 14, 16, 17, 5, 7, 9, 11, 6, 8, 10, 12, 19, 21, 23, 25, 20, 22, 24, 26],
    "Humanoid": list(range(50)),
}

PAPER = {
    "inertia": (O(3), 5 * Scalar + 5 * V, V ** 2),
    "pendulum": (O2eR3(), 4 * V, Scalar),
    **{f"mujoco_{k}": v for k, v in MUJOCO.items()},
}
