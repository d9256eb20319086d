"""Matrix groups given by generators, with emlp's conventions.

A :class:`Group` acting on R^d is described by
``discrete_generators`` (M, d, d) and ``lie_algebra`` (N, d, d), both float64 tensors.
Every element is a product of ``expm(sum_i z_i A_i)`` and words in the discrete generators.

Families (emlp conventions, so code and numbers carry over):

* ``SO(n)``, ``O(n)``, ``SL(n)``, ``GL(n)`` on R^n; ``Trivial(n)`` on R^n.
* ``Z(n)``, ``S(n)`` on R^n by permutation matrices; ``D(k)`` (dihedral, order 2k) on R^2.
* ``SO13`` (proper Lorentz group, SO(1,3) incl. -I), ``SO13p`` (identity component),
  ``O13`` = ``Lorentz`` (full Lorentz group) on R^4 with metric diag(-1, 1, 1, 1).
* ``Embed(G, d, slice)``: G acting on coordinates ``slice`` of R^d, identity elsewhere;
  ``SO2eR3`` / ``O2eR3``: SO(2) / O(2) acting on R^3 about the z axis.
* ``G1 * G2`` = ``DirectProduct(G1, G2)``: emlp's direct product, (g1, g2) acting on the tensor product
  R^(d1 d2) as ``kron(g1, g2)`` (so ``V(G1 * G2)`` has size d1 d2, as in emlp).
* ``BlockProduct(G1, G2, ...)``: the same abstract group acting block-diagonally on the direct sum
  R^(d1 + d2): the group of reps that combine reps of different groups (``V(G1) * V(G2)``,
  ``V(G1) + V(G2)``), where each factor acts on its own coordinate block.
* emlp's other groups: ``C(k)``, ``DkeR3(k)``, ``Scaling(n)``, ``Parity()``, ``TimeReversal()``,
  ``SO11p()``, ``O11()``, ``Sp(m)``, ``Cube()``, ``RubiksCube()``, ``ZksZnxZn(k, n)``.
  ``U(n)`` / ``SU(n)`` are complex and not supported (see :func:`U`).
* ``Group.from_generators(discrete=..., lie_algebra=..., name=...)``: any custom group.

Groups compare and hash by ``(name, params)`` so they can key caches; custom groups include a
digest of their generators in ``params``.
"""
from __future__ import annotations

import hashlib
import itertools
from typing import Callable, Iterable, Sequence

import numpy as np
import torch

__all__ = [
    "Group", "DirectProduct", "BlockProduct", "SO", "O", "SL", "GL", "Z", "C", "S", "D", "Trivial", "SO13",
    "SO13p", "O13", "Lorentz", "Embed", "SO2eR3", "O2eR3", "DkeR3", "Reflection", "Scaling", "Parity",
    "TimeReversal", "SO11p", "O11", "Sp", "Cube", "RubiksCube", "ZksZnxZn", "U", "SU", "BY_NAME", "by_name",
]

_DT = torch.float64


def _as_generators(x, d: int | None, what: str) -> torch.Tensor:
    if x is None:
        if d is None:
            raise ValueError(f"cannot infer the dimension: no {what} given")
        return torch.zeros((0, d, d), dtype=_DT)
    t = torch.as_tensor(np.asarray(x, dtype=np.float64) if not isinstance(x, torch.Tensor) else x)
    t = t.to(_DT)
    if t.ndim == 2:
        t = t[None]
    if t.ndim != 3 or t.shape[1] != t.shape[2]:
        raise ValueError(f"{what} must have shape (M, d, d), got {tuple(t.shape)}")
    if d is not None and t.shape[0] > 0 and t.shape[1] != d:
        raise ValueError(f"{what} act on R^{t.shape[1]} but the group acts on R^{d}")
    if t.shape[0] == 0 and d is not None:
        t = torch.zeros((0, d, d), dtype=_DT)
    if not torch.isfinite(t).all():
        raise ValueError(f"{what} contain non-finite entries")
    return t.contiguous()


def _digest(*tensors: torch.Tensor) -> str:
    h = hashlib.sha256()
    for t in tensors:
        h.update(str(tuple(t.shape)).encode())
        h.update(np.ascontiguousarray(t.numpy()).tobytes())
    return h.hexdigest()[:16]


class Group:
    """A matrix group acting on R^d, given by discrete generators and a Lie algebra basis.

    Attributes: ``d``, ``discrete_generators`` (M, d, d), ``lie_algebra`` (N, d, d),
    ``blocks`` (tuple of (lo, hi) coordinate ranges each left invariant by the group; the whole space
    for a plain group, the factors' spaces for a product group).
    """

    def __init__(self, name: str, params: tuple, discrete_generators, lie_algebra, d: int | None = None,
                 blocks: Sequence[tuple[int, int]] | None = None):
        if d is None:
            for x in (discrete_generators, lie_algebra):
                if x is not None and np.asarray(x).size > 0:
                    d = int(np.asarray(x).shape[-1])
                    break
        self.discrete_generators = _as_generators(discrete_generators, d, "discrete generators")
        d = self.discrete_generators.shape[-1]
        self.lie_algebra = _as_generators(lie_algebra, d, "Lie algebra generators")
        if self.lie_algebra.shape[-1] != d:
            raise ValueError("discrete generators and Lie algebra act on different dimensions")
        if d < 1:
            raise ValueError("a group must act on R^d with d >= 1")
        self.d = int(d)
        self.name = str(name)
        self.params = tuple(params)
        self.blocks = tuple((int(a), int(b)) for a, b in (blocks or [(0, self.d)]))
        self._check_blocks()
        self._orth = None
        self._perm = None

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def from_generators(cls, discrete=None, lie_algebra=None, name: str = "G",
                        blocks: Sequence[int] | None = None) -> "Group":
        """A custom group from its generators; ``blocks`` optionally lists sizes of invariant
        coordinate blocks (so ``BlockV(G, i)`` can address each)."""
        dg = None if discrete is None else _as_generators(discrete, None, "discrete generators")
        d = None if dg is None or dg.shape[0] == 0 else dg.shape[-1]
        la = None if lie_algebra is None else _as_generators(lie_algebra, d, "Lie algebra generators")
        if d is None and la is not None and la.shape[0] > 0:
            d = la.shape[-1]
        if d is None:
            raise ValueError("from_generators needs at least one generator (or use Trivial(n))")
        dg = _as_generators(dg, d, "discrete generators") if dg is not None else torch.zeros((0, d, d), dtype=_DT)
        la = _as_generators(la, d, "Lie algebra generators") if la is not None else torch.zeros((0, d, d), dtype=_DT)
        bl = None
        if blocks is not None:
            sizes = [int(b) for b in blocks]
            if sum(sizes) != d or any(b <= 0 for b in sizes):
                raise ValueError(f"block sizes {sizes} must be positive and sum to d={d}")
            offs = np.cumsum([0] + sizes)
            bl = [(int(offs[i]), int(offs[i + 1])) for i in range(len(sizes))]
        return cls(name, ("custom", _digest(dg, la), tuple(bl or ())), dg, la, d=d, blocks=bl)

    def _check_blocks(self):
        lo = 0
        for a, b in self.blocks:
            if a != lo or b <= a:
                raise ValueError(f"blocks {self.blocks} must tile 0..{self.d} contiguously")
            lo = b
        if lo != self.d:
            raise ValueError(f"blocks {self.blocks} must tile 0..{self.d}")
        if len(self.blocks) > 1:
            mask = torch.zeros(self.d, self.d, dtype=torch.bool)
            for a, b in self.blocks:
                mask[a:b, a:b] = True
            for gens in (self.discrete_generators, self.lie_algebra):
                if gens.shape[0] and gens[:, ~mask].abs().max() > 1e-12:
                    raise ValueError("generators are not block diagonal with respect to the declared blocks")

    # ---- properties ---------------------------------------------------------------------------
    def num_constraints(self) -> int:
        """How many linear constraints each generator imposes on an equivariant map: the number of
        discrete generators plus the dimension of the Lie algebra (emlp's ``num_constraints``)."""
        nd = 0 if self.discrete_generators is None else int(self.discrete_generators.shape[0])
        nl = 0 if self.lie_algebra is None else int(self.lie_algebra.shape[0])
        return nd + nl

    @property
    def is_orthogonal(self) -> bool:
        """All elements are orthogonal matrices (so V* = V)."""
        if self._orth is None:
            eye = torch.eye(self.d, dtype=_DT)
            ok = True
            if self.discrete_generators.shape[0]:
                h = self.discrete_generators
                ok &= bool(((h @ h.transpose(1, 2)) - eye).abs().max() < 1e-10)
            if self.lie_algebra.shape[0]:
                a = self.lie_algebra
                ok &= bool((a + a.transpose(1, 2)).abs().max() < 1e-10)
            self._orth = ok
        return self._orth

    @property
    def is_permutation(self) -> bool:
        """Finite group of permutation matrices (no Lie algebra)."""
        if self._perm is None:
            h = self.discrete_generators
            ok = self.lie_algebra.shape[0] == 0 or bool(self.lie_algebra.abs().max() == 0)
            if ok and h.shape[0]:
                ok = bool(((h == 0) | (h == 1)).all() and (h.sum(1) == 1).all() and (h.sum(2) == 1).all())
            self._perm = ok
        return self._perm

    @property
    def is_signed_permutation(self) -> bool:
        """Finite group of signed permutation matrices (entries in {0, +-1}, one per row/col)."""
        h = self.discrete_generators
        if self.lie_algebra.shape[0] and self.lie_algebra.abs().max() > 0:
            return False
        a = h.abs()
        return bool(((a == 0) | (a == 1)).all() and (a.sum(1) == 1).all() and (a.sum(2) == 1).all())

    @property
    def factors(self) -> tuple["Group", ...]:
        return (self,)

    # ---- sampling -----------------------------------------------------------------------------
    def samples(self, n: int, generator: torch.Generator | int | None = None, scale: float | None = None) -> torch.Tensor:
        """``n`` random elements (n, d, d) float64: expm of a random Lie algebra combination times a
        random word in the discrete generators. ``generator`` may be a torch.Generator or a seed."""
        if isinstance(generator, int):
            generator = torch.Generator().manual_seed(generator)
        n = int(n)
        out = torch.eye(self.d, dtype=_DT).repeat(n, 1, 1)
        la, dg = self.lie_algebra, self.discrete_generators
        if la.shape[0]:
            s = scale if scale is not None else (1.0 if self.is_orthogonal else 0.3)
            z = torch.randn(n, la.shape[0], generator=generator, dtype=_DT) * s
            out = torch.linalg.matrix_exp(torch.einsum("nk,kij->nij", z, la))
        if dg.shape[0]:
            maxlen = 2 * dg.shape[0] + 8
            lens = torch.randint(0, maxlen + 1, (n,), generator=generator)
            idx = torch.randint(0, dg.shape[0], (n, maxlen), generator=generator)
            for j in range(maxlen):
                m = (lens > j)
                if m.any():
                    out[m] = out[m] @ dg[idx[m, j]]
        return out

    def sample(self) -> torch.Tensor:
        """One random element (d, d)."""
        return self.samples(1)[0]

    # ---- algebra ------------------------------------------------------------------------------
    def __mul__(self, other: "Group") -> "DirectProduct":
        """emlp's direct product: acts on the tensor product of the base spaces (see :class:`DirectProduct`;
        :class:`BlockProduct` acts on their direct sum)."""
        if not isinstance(other, Group):
            return NotImplemented
        return DirectProduct(self, other)

    def __eq__(self, other) -> bool:
        return isinstance(other, Group) and (self.name, self.params) == (other.name, other.params)

    def __hash__(self) -> int:
        return hash((self.name, self.params))

    def __repr__(self) -> str:
        return self.name

    @property
    def key(self) -> str:
        """A stable string identifying the group and its generators (for disk cache keys)."""
        return f"{self.name}|{self.params!r}|{_digest(self.discrete_generators, self.lie_algebra)}"


class DirectProduct(Group):
    """The direct product G1 x G2 acting on the tensor product R^(d1 d2): (g1, g2) -> kron(g1, g2).

    emlp's ``G1 * G2``: discrete generators ``kron(h1, I)``, ``kron(I, h2)``, Lie algebra ``kron(A1, I)``,
    ``kron(I, A2)``. ``V(G1 * G2)`` is the d1 d2-dimensional tensor product rep, so e.g.
    ``Hom(V, V)`` of ``Z(2) * Z(2)`` has dimension 4 (the group algebra of Z2 x Z2 on R^4).
    For the same group acting on the direct sum R^(d1 + d2) use :class:`BlockProduct`.

    Examples:
        >>> G = Z(2) * Z(2)
        >>> G.d, repr(G)
        (4, 'Z(2)xZ(2)')
    """

    def __init__(self, G1: Group, G2: Group):
        for g in (G1, G2):
            if not isinstance(g, Group):
                raise TypeError(f"DirectProduct factors must be Groups, got {type(g).__name__}")
        I1, I2 = torch.eye(G1.d, dtype=_DT), torch.eye(G2.d, dtype=_DT)
        dgs = [torch.kron(h, I2) for h in G1.discrete_generators] + [torch.kron(I1, h) for h in G2.discrete_generators]
        las = [torch.kron(A, I2) for A in G1.lie_algebra] + [torch.kron(I1, A) for A in G2.lie_algebra]
        self.G1, self.G2 = G1, G2
        super().__init__(f"{G1!r}x{G2!r}", ("DirectProduct", (G1.name, G1.params), (G2.name, G2.params)),
                         torch.stack(dgs) if dgs else None, torch.stack(las) if las else None, d=G1.d * G2.d)


class BlockProduct(Group):
    """The direct product G1 x G2 x ... acting block-diagonally on R^(d1 + d2 + ...).

    Each factor acts on its own coordinate block (``factor_range(i)``); this is the group of the reps
    that combine reps of different groups (``V(G1) * V(G2)``, ``V(G1) + V(G2)``,
    ``rep.lift(BlockProduct(G1, G2), factor=i)``). Elements are block-diagonal matrices;
    ``rep.rho({G1: g1, G2: g2})`` builds one from the factors' elements, as emlp's reps of product groups
    take a dict. emlp's ``G1 * G2`` is :class:`DirectProduct` (the tensor-product action).
    """

    def __init__(self, *groups: Group):
        flat: list[Group] = []
        for g in groups:
            if not isinstance(g, Group):
                raise TypeError(f"BlockProduct factors must be Groups, got {type(g).__name__}")
            flat.extend(g.factors)
        if len(flat) < 2:
            raise ValueError("a block product needs at least two factors")
        self._factors = tuple(flat)
        d = sum(g.d for g in flat)
        offs = np.cumsum([0] + [g.d for g in flat])
        dgs, las = [], []
        for i, g in enumerate(flat):
            a, b = int(offs[i]), int(offs[i + 1])
            for h in g.discrete_generators:
                m = torch.eye(d, dtype=_DT)
                m[a:b, a:b] = h
                dgs.append(m)
            for A in g.lie_algebra:
                m = torch.zeros(d, d, dtype=_DT)
                m[a:b, a:b] = A
                las.append(m)
        blocks = []
        for i, g in enumerate(flat):
            blocks.extend((int(offs[i]) + lo, int(offs[i]) + hi) for lo, hi in g.blocks)
        self.offsets = tuple(int(o) for o in offs)
        super().__init__(" x ".join(repr(g) for g in flat), tuple((g.name, g.params) for g in flat),
                         torch.stack(dgs) if dgs else None, torch.stack(las) if las else None, d=d,
                         blocks=blocks)

    @property
    def factors(self) -> tuple[Group, ...]:
        return self._factors

    def factor_range(self, i: int) -> tuple[int, int]:
        """Coordinates (lo, hi) of factor i's base space."""
        if not 0 <= i < len(self._factors):
            raise ValueError(f"factor {i} out of range for {self!r}")
        return self.offsets[i], self.offsets[i + 1]

    def element(self, parts: dict | Sequence[torch.Tensor]) -> torch.Tensor:
        """The block-diagonal element (..., d, d) of the factors' elements, given in factor order or as a
        dict {factor group: element(s)} (emlp's form); batched elements broadcast."""
        if isinstance(parts, dict):
            missing = [repr(g) for g in dict.fromkeys(self._factors) if g not in parts]
            if missing:
                raise ValueError(f"an element of {self!r} needs elements of {', '.join(missing)}")
            parts = [parts[g] for g in self._factors]
        parts = [torch.as_tensor(p, dtype=_DT) for p in parts]
        if len(parts) != len(self._factors):
            raise ValueError(f"{self!r} has {len(self._factors)} factors, got {len(parts)} elements")
        for p, g in zip(parts, self._factors):
            if p.shape[-2:] != (g.d, g.d):
                raise ValueError(f"an element of {g!r} has shape (..., {g.d}, {g.d}), got {tuple(p.shape)}")
        batch = torch.broadcast_shapes(*(p.shape[:-2] for p in parts))
        out = torch.zeros(batch + (self.d, self.d), dtype=_DT)
        for i, p in enumerate(parts):
            a, b = self.factor_range(i)
            out[..., a:b, a:b] = p
        return out

    def __repr__(self) -> str:
        return "(" + self.name + ")"


# ---- families ---------------------------------------------------------------------------------
def _check_n(n, lo=1):
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < lo:
        raise ValueError(f"group size must be an integer >= {lo}, got {n!r}")
    return int(n)


def _so_algebra(n: int) -> torch.Tensor:
    gens = []
    for i, j in itertools.combinations(range(n), 2):
        A = torch.zeros(n, n, dtype=_DT)
        A[i, j], A[j, i] = 1.0, -1.0
        gens.append(A)
    return torch.stack(gens) if gens else torch.zeros((0, n, n), dtype=_DT)


def SO(n: int) -> Group:
    """Special orthogonal group SO(n) on R^n."""
    n = _check_n(n)
    return Group(f"SO({n})", ("SO", n), None, _so_algebra(n), d=n)


def O(n: int) -> Group:
    """Orthogonal group O(n) on R^n (SO(n) plus the reflection x0 -> -x0)."""
    n = _check_n(n)
    R = torch.eye(n, dtype=_DT)
    R[0, 0] = -1
    return Group(f"O({n})", ("O", n), R[None], _so_algebra(n), d=n)


def GL(n: int) -> Group:
    """General linear group GL(n) (identity component plus a reflection)."""
    n = _check_n(n)
    la = torch.zeros(n * n, n, n, dtype=_DT)
    for k in range(n * n):
        la[k, k // n, k % n] = 1.0
    R = torch.eye(n, dtype=_DT)
    R[0, 0] = -1
    return Group(f"GL({n})", ("GL", n), R[None], la, d=n)


def SL(n: int) -> Group:
    """Special linear group SL(n) (traceless Lie algebra)."""
    n = _check_n(n, 2)
    gens = []
    for i in range(n):
        for j in range(n):
            if i != j:
                A = torch.zeros(n, n, dtype=_DT)
                A[i, j] = 1.0
                gens.append(A)
    for i in range(n - 1):
        A = torch.zeros(n, n, dtype=_DT)
        A[i, i], A[n - 1, n - 1] = 1.0, -1.0
        gens.append(A)
    return Group(f"SL({n})", ("SL", n), None, torch.stack(gens), d=n)


def Trivial(n: int) -> Group:
    """The trivial group acting on R^n."""
    n = _check_n(n)
    return Group(f"Trivial({n})", ("Trivial", n), None, None, d=n)


def Z(n: int) -> Group:
    """Cyclic group Z_n acting on R^n by cyclic shifts."""
    n = _check_n(n)
    return Group(f"Z({n})", ("Z", n), torch.roll(torch.eye(n, dtype=_DT), 1, dims=0)[None], None, d=n)


def S(n: int) -> Group:
    """Symmetric group S_n acting on R^n by permutations (generated by transpositions (0 i))."""
    n = _check_n(n)
    gens = []
    for i in range(1, n):
        P = torch.eye(n, dtype=_DT)
        P[[0, i]] = P[[i, 0]]
        gens.append(P)
    return Group(f"S({n})", ("S", n), torch.stack(gens) if gens else None, None, d=n)


def _rotation(k: int) -> torch.Tensor:
    """The 2-D rotation by 2 pi / k (exact entries for k = 1, 2, 4)."""
    if k == 4:
        return torch.tensor([[0.0, -1.0], [1.0, 0.0]], dtype=_DT)
    if k == 2:
        return -torch.eye(2, dtype=_DT)
    if k == 1:
        return torch.eye(2, dtype=_DT)
    th = 2 * np.pi / k
    return torch.tensor([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]], dtype=_DT)


def C(k: int) -> Group:
    """Cyclic group of order k acting on R^2 by rotations by 2 pi / k (emlp's ``C(k)``; ``Z(k)``
    is the same abstract group acting on R^k by cyclic shifts)."""
    k = _check_n(k)
    return Group(f"C({k})", ("C", k), _rotation(k)[None], None, d=2)


def D(k: int) -> Group:
    """Dihedral group of order 2k acting on R^2 (rotation by 2 pi / k and the reflection x -> -x)."""
    k = _check_n(k)
    M = torch.tensor([[-1.0, 0.0], [0.0, 1.0]], dtype=_DT)
    return Group(f"D({k})", ("D", k), torch.stack([_rotation(k), M]), None, d=2)


def Reflection(n: int = 1, axes: Iterable[int] = (0,), name: str | None = None) -> Group:
    """Z2 acting on R^n by negating the given coordinates (e.g. a mirror; pseudoscalars flip sign)."""
    n = _check_n(n)
    R = torch.eye(n, dtype=_DT)
    axes = tuple(int(a) for a in axes)
    for a in axes:
        R[a, a] = -1.0
    return Group(name or f"Reflection({n},{list(axes)})", ("Reflection", n, axes), R[None], None, d=n)


def _lorentz_algebra() -> torch.Tensor:
    la = torch.zeros(6, 4, 4, dtype=_DT)
    for i in range(3):  # boosts
        la[i, 1 + i, 0] = la[i, 0, 1 + i] = 1.0
    for k, (i, j) in enumerate([(1, 2), (2, 3), (3, 1)]):  # rotations
        la[3 + k, i, j], la[3 + k, j, i] = 1.0, -1.0
    return la


def O13() -> Group:
    """Full Lorentz group O(1,3) on R^4, metric diag(-1,1,1,1): boosts, rotations, parity, time reversal."""
    P = torch.eye(4, dtype=_DT)
    P[1:, 1:] *= -1
    Tr = torch.eye(4, dtype=_DT)
    Tr[0, 0] = -1
    return Group("O(1,3)", ("O13",), torch.stack([P, Tr]), _lorentz_algebra(), d=4)


def SO13p() -> Group:
    """Proper orthochronous Lorentz group SO+(1,3) on R^4."""
    return Group("SO+(1,3)", ("SO13p",), None, _lorentz_algebra(), d=4)


def SO13() -> Group:
    """Proper Lorentz group SO(1,3) on R^4 (SO+(1,3) and -I)."""
    return Group("SO(1,3)", ("SO13",), -torch.eye(4, dtype=_DT)[None], _lorentz_algebra(), d=4)


Lorentz = O13


def Embed(G: Group, d: int, slice_: slice | Sequence[int] | int) -> Group:
    """G acting on the coordinates ``slice_`` of R^d (identity on the others)."""
    if not isinstance(G, Group):
        raise TypeError(f"Embed needs a Group, got {type(G).__name__}")
    d = _check_n(d)
    if isinstance(slice_, int):
        slice_ = slice(slice_)
    idx = list(range(d))[slice_] if isinstance(slice_, slice) else [int(i) for i in slice_]
    if len(idx) != G.d or len(set(idx)) != len(idx) or any(not 0 <= i < d for i in idx):
        raise ValueError(f"slice {slice_} of R^{d} must pick {G.d} distinct coordinates")
    ix = torch.tensor(idx)
    dg = torch.eye(d, dtype=_DT).repeat(G.discrete_generators.shape[0], 1, 1)
    dg[:, ix[:, None], ix[None, :]] = G.discrete_generators
    la = torch.zeros(G.lie_algebra.shape[0], d, d, dtype=_DT)
    la[:, ix[:, None], ix[None, :]] = G.lie_algebra
    return Group(f"{G!r}eR{d}" if idx == list(range(G.d)) else f"Embed({G!r},{d},{idx})",
                 ("Embed", G.name, G.params, d, tuple(idx)), dg, la, d=d)


def SO2eR3() -> Group:
    """SO(2) rotations about the z axis acting on R^3."""
    return Embed(SO(2), 3, slice(2))


def O2eR3() -> Group:
    """O(2) (rotations about z and the reflection x -> -x) acting on R^3."""
    return Embed(O(2), 3, slice(2))


def DkeR3(k: int) -> Group:
    """The dihedral group D(k) acting on R^3 about the z axis (emlp's ``DkeR3``)."""
    return Embed(D(k), 3, slice(2))


def Scaling(n: int) -> Group:
    """Positive scalings x -> e^t x of R^n (Lie algebra spanned by the identity)."""
    n = _check_n(n)
    return Group(f"Scaling({n})", ("Scaling", n), None, torch.eye(n, dtype=_DT)[None], d=n)


def Parity() -> Group:
    """Spatial parity diag(1, -1, -1, -1) on R^(1+3) (time first, as the Lorentz groups)."""
    P = -torch.eye(4, dtype=_DT)
    P[0, 0] = 1.0
    return Group("Parity", ("Parity",), P[None], None, d=4)


def TimeReversal() -> Group:
    """Time reversal diag(-1, 1, 1, 1) on R^(1+3)."""
    Tr = torch.eye(4, dtype=_DT)
    Tr[0, 0] = -1.0
    return Group("TimeReversal", ("TimeReversal",), Tr[None], None, d=4)


def SO11p() -> Group:
    """The identity component of the Lorentz group O(1,1) on R^(1+1) (boosts)."""
    return Group("SO+(1,1)", ("SO11p",), None, torch.tensor([[[0.0, 1.0], [1.0, 0.0]]], dtype=_DT), d=2)


def O11() -> Group:
    """The Lorentz group O(1,1) on R^(1+1): boosts, -I and time reversal diag(-1, 1)."""
    Tr = torch.eye(2, dtype=_DT)
    Tr[0, 0] = -1.0
    return Group("O(1,1)", ("O11",), torch.stack([-torch.eye(2, dtype=_DT), Tr]),
                 torch.tensor([[[0.0, 1.0], [1.0, 0.0]]], dtype=_DT), d=2)


def Sp(m: int) -> Group:
    """The symplectic group Sp(2m, R) on R^(2m) (emlp's ``Sp(m)``): g^T J g = J, J = [[0, I], [-I, 0]]."""
    m = _check_n(m)
    la = torch.zeros(m * (2 * m + 1), 2 * m, 2 * m, dtype=_DT)
    k = 0
    for i in range(m):  # [[A, 0], [0, -A^T]]
        for j in range(m):
            la[k, i, j] = 1.0
            la[k, m + j, m + i] = -1.0
            k += 1
    for i in range(m):  # [[0, B], [C, 0]] with B, C symmetric
        for j in range(i + 1):
            la[k, m + i, j] = la[k, m + j, i] = 1.0
            k += 1
            la[k, i, m + j] = la[k, j, m + i] = 1.0
            k += 1
    return Group(f"Sp({m})", ("Sp", m), None, la, d=2 * m)


def _perm_matrix(perm) -> torch.Tensor:
    """emlp's ``LazyPerm(perm)``: the matrix P with (P x) = x[perm]."""
    perm = torch.as_tensor(np.array(perm), dtype=torch.long)
    return torch.eye(len(perm), dtype=_DT)[perm]


def Cube() -> Group:
    """The 24 rotations of a cube acting on its 6 faces by permutations (emlp's ``Cube``)."""
    gens = [_perm_matrix([4, 1, 0, 3, 5, 2]), _perm_matrix([3, 0, 2, 5, 4, 1])]
    return Group("Cube", ("Cube",), torch.stack(gens), None, d=6)


def _cube_pad(perm: np.ndarray) -> np.ndarray:
    padded = np.zeros((6, 9), dtype=perm.dtype)
    padded[:, :4] = perm.reshape(6, 8)[:, :4]
    padded[:, 5:] = perm.reshape(6, 8)[:, 4:]
    return padded


def _cube_unpad(padded: np.ndarray) -> np.ndarray:
    return np.concatenate([padded[:, :4], padded[:, 5:]], -1).reshape(-1)


def RubiksCube() -> Group:
    """The 3x3 Rubik's cube group acting on the 48 movable facelets by permutations, generated by the
    quarter turns of the six faces (emlp's ``RubiksCube``; faces ordered U, F, R, B, L, D)."""
    order = _cube_pad(np.arange(48))
    order[0, :] = np.rot90(order[0].reshape(3, 3), 1).reshape(9)  # the Up face turns
    frbl = np.array([1, 2, 3, 4])
    order[frbl, :3] = order[np.roll(frbl, 1), :3]  # and carries the top rows of F, R, B, L
    up = _cube_unpad(order)
    rot_front = _cube_pad(np.arange(48))
    urdl = np.array([0, 2, 5, 4])
    rot_front[urdl, :] = rot_front[np.roll(urdl, 1), :]
    rot_front = _cube_unpad(rot_front)
    rot_back = np.argsort(rot_front)
    rot_left = _cube_pad(np.arange(48))
    ufdb = np.array([0, 1, 5, 3])
    rot_left[ufdb, :] = rot_left[np.roll(ufdb, 1), :]
    rot_left = _cube_unpad(rot_left)
    rot_right = np.argsort(rot_left)
    perms = [up, rot_right[up[rot_left]], rot_back[up[rot_front]], rot_left[up[rot_right]],
             rot_front[up[rot_back]], rot_right[rot_right[up[rot_left[rot_left]]]]]
    return Group("RubiksCube", ("RubiksCube",), torch.stack([_perm_matrix(p) for p in perms]), None, d=48)


def ZksZnxZn(k: int, n: int) -> Group:
    """Z_k (rotations by 360/k degrees, k in {2, 4}) semidirect Z_n x Z_n (cyclic translations) acting on
    k n x n images stacked (R^(k n n), row-major): the p4 / p2 group of the first group-equivariant CNNs
    (emlp's ``ZksZnxZn``)."""
    k, n = _check_n(k), _check_n(n)
    if k not in (2, 4):
        raise ValueError(f"ZksZnxZn needs k = 2 or 4 (rotations by 180 or 90 degrees), got {k}")
    In, Ik = torch.eye(n, dtype=_DT), torch.eye(k, dtype=_DT)
    nshift = torch.roll(In, 1, dims=0)
    kshift = torch.roll(Ik, 1, dims=0)
    rot = _perm_matrix(np.rot90(np.arange(n * n).reshape(n, n), 4 // k).reshape(-1))
    gens = [torch.kron(torch.kron(Ik, nshift), In), torch.kron(torch.kron(Ik, In), nshift), torch.kron(kshift, rot)]
    return Group(f"ZksZnxZn({k},{n})", ("ZksZnxZn", k, n), torch.stack(gens), None, d=k * n * n)


_COMPLEX = ("complex groups are not supported: rpp's reps, bases and layers are real (float64 solver, real "
            "weights); a unitary group acts on C^n, which as a real group is a subgroup of SO(2n) whose real "
            "reps mix the real and imaginary parts; use SO(2n) or the group's real form instead")


def U(n: int) -> Group:
    """emlp's unitary group U(n) on C^n: not supported (complex; raises NotImplementedError saying why)."""
    raise NotImplementedError(f"U({n}): {_COMPLEX}")


def SU(n: int) -> Group:
    """emlp's special unitary group SU(n) on C^n: not supported (complex; see :func:`U`)."""
    raise NotImplementedError(f"SU({n}): {_COMPLEX}")


BY_NAME: dict[str, Callable[[], Group]] = {
    "O3": lambda: O(3), "SO3": lambda: SO(3), "SL3": lambda: SL(3), "O2eR3": O2eR3, "SO2eR3": SO2eR3,
}
"""The groups experiments name in their configs (``group: O3``): one registry for all of them."""


def by_name(name: str) -> Group:
    """The group registered as ``name`` in :data:`BY_NAME` (KeyError naming the known ones)."""
    try:
        return BY_NAME[name]()
    except KeyError:
        raise KeyError(f"unknown group {name!r}; known: {', '.join(BY_NAME)}") from None
