"""Representations: base vectors, duals, pseudoscalars, direct sums, tensor products, Hom spaces.

Every representation is an ordered direct sum of *atoms* (non-sum reps). An :class:`Atom` is a
tensor product of *primitives* -- ``V`` (the group's matrices on a coordinate block), ``V*`` (their
inverse transpose) and ``P`` (sign of the determinant on a block, the pseudoscalar). Reps are built
unbound (``V``, ``Scalar``, ``T(2)``) and bound to a group by calling them (``V(G)``). Layout:
a sum concatenates; a tensor product of sums uses the row-major Kronecker layout, so its components
are scattered -- :meth:`Rep.component_indices` gives their positions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import torch

from ..groups import BlockProduct, Group

__all__ = ["Prim", "Atom", "Rep", "HomRep", "V", "Scalar", "PseudoScalar", "T", "BlockV", "uniform_rep",
           "bind"]

_DT = torch.float64


@dataclass(frozen=True, order=True)
class Prim:
    """A primitive factor: kind 'V' (vector), 'Vd' (dual vector) or 'P' (pseudoscalar) acting
    through the group's coordinate block [lo, hi) (None for an unbound rep: the whole space)."""
    kind: str
    lo: int | None = None
    hi: int | None = None

    @property
    def dim(self) -> int:
        if self.kind == "P":
            return 1
        if self.lo is None:
            raise ValueError("an unbound representation has no size; bind it to a group first, e.g. V(G)")
        return self.hi - self.lo

    def dual(self) -> "Prim":
        return Prim({"V": "Vd", "Vd": "V", "P": "P"}[self.kind], self.lo, self.hi)

    def block(self, g: torch.Tensor) -> torch.Tensor:
        return g[..., self.lo:self.hi, self.lo:self.hi]

    def rho(self, g: torch.Tensor) -> torch.Tensor:
        b = self.block(g)
        if self.kind == "V":
            return b
        if self.kind == "Vd":
            return torch.linalg.inv(b).transpose(-1, -2)
        return torch.sign(torch.linalg.det(b))[..., None, None]

    def drho(self, A: torch.Tensor) -> torch.Tensor:
        b = self.block(A)
        if self.kind == "V":
            return b
        if self.kind == "Vd":
            return -b.transpose(-1, -2)
        return torch.zeros(A.shape[:-2] + (1, 1), dtype=A.dtype)

    def __repr__(self) -> str:
        s = {"V": "V", "Vd": "V*", "P": "P"}[self.kind]
        return s if self.lo is None else f"{s}[{self.lo}:{self.hi}]"


# ---- reps ------------------------------------------------------------------------------------
class Rep:
    """A (possibly unbound) group representation: an ordered direct sum of atoms.

    ``size()``, ``rho(g)``, ``drho(A)``, ``components()``, ``component_indices()``,
    ``equivariant_basis()``, ``equivariant_projector()``; algebra ``+ * ** >> << .T dual() n*rep``.
    """

    _rpp_internal = True  # the subclasses below; see __init_subclass__

    def __init_subclass__(cls, **kw):
        # emlp documents custom reps as Rep subclasses with their own rho/size; here a rep is a sum and
        # product of atoms and everything (bases, gates, layouts) is read from those, so such a subclass
        # would be silently wrong (a wrong size, an empty basis): refuse it where it is defined
        super().__init_subclass__(**kw)
        if not cls.__dict__.get("_rpp_internal") and {"rho", "drho", "size"} & set(cls.__dict__):
            raise TypeError(
                f"{cls.__name__}: rpp reps are built from atoms (Scalar, V, V.T, PseudoScalar, their sums, "
                "products and powers), not by overriding rho/drho/size as in emlp; express the rep through those, "
                "or act on a group of your own (rpp.groups.Group.from_generators) with V")

    # _comps: tuple[(Atom, start)] in the canonical concatenated layout; _perm: None or LongTensor
    # (size,) with own position of canonical position i = _perm[i].
    def __init__(self, comps: Sequence[tuple["Atom", int]] = (), perm: torch.Tensor | None = None,
                 G: Group | None = None):
        self._comps_ = tuple(comps)
        self._perm_ = perm
        self._G = G

    # ---- layout (overridden lazily by HomRep) ----
    def _layout(self) -> tuple[tuple[tuple["Atom", int], ...], torch.Tensor | None]:
        return self._comps_, self._perm_

    @property
    def G(self) -> Group | None:
        """The group this rep is bound to (None if unbound)."""
        return self._G

    def size(self) -> int:
        """Dimension of the representation space."""
        comps, _ = self._layout()
        return sum(a.size() for a, _ in comps)

    def __len__(self) -> int:
        return self.size()

    @property
    def is_bound(self) -> bool:
        return self._G is not None

    def components(self) -> list[tuple["Atom", int, int]]:
        """``[(atom, start, stop)]`` in this rep's own order: ``x[..., start:stop]`` transforms by atom.
        Raises ValueError for a tensor product of sums (use :meth:`component_indices`)."""
        comps, perm = self._layout()
        if perm is not None:
            raise ValueError(f"{self!r} is a tensor product of sums whose components are not contiguous; "
                             "use component_indices()")
        return [(a, s, s + a.size()) for a, s in comps]

    def component_indices(self) -> list[tuple["Atom", torch.Tensor]]:
        """``[(atom, index)]``: ``x[..., index]`` (index a LongTensor of length atom.size()) transforms by atom."""
        comps, perm = self._layout()
        out = []
        for a, s in comps:
            idx = torch.arange(s, s + a.size())
            out.append((a, idx if perm is None else perm[idx]))
        return out

    def atoms(self) -> list["Atom"]:
        """Distinct atoms, in order of first appearance."""
        seen = {}
        for a, _ in self._layout()[0]:
            seen.setdefault(a, None)
        return list(seen)

    @property
    def is_scalar(self) -> bool:
        """True if the group acts trivially (every component is a scalar)."""
        return all(a.is_scalar for a, _ in self._layout()[0])

    # ---- matrices ----
    def _dense(self, x: torch.Tensor, fn: str) -> torch.Tensor:
        self._require_bound()
        if isinstance(x, dict):
            if not isinstance(self._G, BlockProduct):
                x = x[self._G] if self._G in x else x
            else:
                x = self._G.element(x)
        x = torch.as_tensor(x, dtype=_DT)
        if x.shape[-2:] != (self._G.d, self._G.d):
            raise ValueError(f"expected group matrices of shape (..., {self._G.d}, {self._G.d}), got {tuple(x.shape)}")
        n = self.size()
        out = torch.zeros(x.shape[:-2] + (n, n), dtype=_DT)
        for a, idx in self.component_indices():
            out[..., idx[:, None], idx[None, :]] = getattr(a, "_" + fn)(x)
        return out

    def rho(self, g: torch.Tensor) -> torch.Tensor:
        """Dense representation matrix (size, size) of g (d, d); batched for g (n, d, d). For a rep of a
        block product, g may also be a dict {factor group: element(s)} (emlp's form)."""
        return self._dense(g, "rho")

    def drho(self, A: torch.Tensor) -> torch.Tensor:
        """Dense Lie algebra representation matrix (size, size) of A (d, d); batched for (n, d, d)."""
        return self._dense(A, "drho")

    def rho_dense(self, g: torch.Tensor) -> torch.Tensor:
        """Batched alias of :meth:`rho`: (n, d, d) -> (n, size, size)."""
        return self.rho(g)

    # ---- algebra ----
    def _require_bound(self):
        if self._G is None:
            raise ValueError(f"{self!r} is not bound to a group; call it on one first, e.g. rep(O(3))")

    def _bound_to(self, G: Group) -> bool:
        """Check that this rep may be bound to G; True if it already is."""
        if not isinstance(G, Group):
            raise TypeError(f"a representation can only be bound to a Group, got {type(G).__name__}")
        if self._G is not None:
            if self._G == G:
                return True
            raise ValueError(f"{self!r} is already bound to {self._G!r}, cannot rebind to {G!r}")
        return False

    def __call__(self, G: Group) -> "Rep":
        """Bind this rep to the group G."""
        if self._bound_to(G):
            return self
        comps, perm = self._layout()
        if len(comps) == 1 and perm is None:
            return comps[0][0](G)
        return Rep([(a(G), None) for a, _ in comps], perm, G)._renumber()

    def dual(self) -> "Rep":
        """The dual representation rho(g)^-T."""
        if isinstance(self, DeferredRep):
            return DeferredRep(lambda G: self(G).dual(), f"({self!r})*")
        comps, perm = self._layout()
        return Rep([(a.dual(), s) for a, s in comps], perm, self._G)

    @property
    def T(self) -> "Rep":
        """The dual representation (emlp's ``V.T``)."""
        return self.dual()

    def lift(self, G: Group, factor: int = 0) -> "Rep":
        """This rep of ``G.factors[factor]`` (or unbound) viewed as a rep of the block product G."""
        if not isinstance(G, Group):
            raise TypeError(f"lift needs a Group, got {type(G).__name__}")
        if not isinstance(G, BlockProduct):
            raise ValueError(f"lift needs a block product BlockProduct(G1, G2, ...), got {G!r}")
        lo, hi = G.factor_range(factor)
        F = G.factors[factor]
        r = self if self._G is not None else self(F)
        if r._G != F:
            raise ValueError(f"{self!r} is a rep of {r._G!r}, not of factor {factor} ({F!r}) of {G!r}")
        return r._shift(G, lo)

    def _shift(self, G: Group, offset: int) -> "Rep":
        comps, perm = self._layout()
        return Rep([(a._shift(G, offset), s) for a, s in comps], perm, G)

    def _embed(self, G: "BlockProduct") -> "Rep":
        """This bound rep as a rep of the block product G, whose factors include all of its group's."""
        if self._G == G:
            return self
        comps, perm = self._layout()
        shift = _factor_shifts(self._G, G)
        return Rep([(a._remap(G, shift), s) for a, s in comps], perm, G)

    def __add__(self, other) -> "Rep":
        if isinstance(other, (int, np.integer)) and not isinstance(other, bool) and other == 0:
            return self
        if not isinstance(other, Rep):
            return NotImplemented
        a, b = _unify(self, other, "+")
        if a._G is None:
            if isinstance(a, DeferredRep) or isinstance(b, DeferredRep):
                return DeferredRep(lambda G: a(G) + b(G), f"{a!r}+{b!r}")
            return Rep([(x, None) for x, _ in a._layout()[0] + b._layout()[0]], None, None)
        ca, pa = a._layout()
        cb, pb = b._layout()
        na = a.size()
        nb = b.size()
        comps = list(ca) + [(x, s + na) for x, s in cb]
        perm = None
        if pa is not None or pb is not None:
            perm = torch.cat([pa if pa is not None else torch.arange(na),
                              (pb if pb is not None else torch.arange(nb)) + na])
        return Rep(comps, perm, a._G)

    def __radd__(self, other) -> "Rep":
        if isinstance(other, (int, np.integer)) and not isinstance(other, bool) and other == 0:
            return self
        return NotImplemented

    def _renumber(self) -> "Rep":
        """Recompute starts (unbound reps carry None starts)."""
        if self._G is None:
            return Rep([(a, None) for a, _ in self._comps_], None, None)
        s, comps = 0, []
        for a, _ in self._comps_:
            comps.append((a, s))
            s += a.size()
        return Rep(comps, self._perm_, self._G)

    def __mul__(self, other) -> "Rep":
        if isinstance(other, (int, np.integer)) and not isinstance(other, bool):
            return _multiplicity(int(other), self)
        if not isinstance(other, Rep):
            return NotImplemented
        a, b = _unify(self, other, "*")
        if a._G is None and (isinstance(a, DeferredRep) or isinstance(b, DeferredRep)
                             or len(a._layout()[0]) != 1 or len(b._layout()[0]) != 1):
            return DeferredRep(lambda G: a(G) * b(G), f"({a!r})⊗({b!r})")
        ca, pa = a._layout()
        cb, pb = b._layout()
        if len(ca) == 1 and len(cb) == 1:
            return ca[0][0]._tensor(cb[0][0])
        nb = b.size()
        comps, perms, s = [], [], 0
        ia, ib = a.component_indices(), b.component_indices()
        for x, i1 in ia:
            for y, i2 in ib:
                at = x._tensor(y)
                comps.append((at, s))
                s += at.size()
                perms.append((i1[:, None] * nb + i2[None, :]).reshape(-1))
        perm = torch.cat(perms) if perms else torch.zeros(0, dtype=torch.long)
        if torch.equal(perm, torch.arange(len(perm))):
            perm = None
        return Rep(comps, perm, a._G)

    def __rmul__(self, other) -> "Rep":
        if isinstance(other, (int, np.integer)) and not isinstance(other, bool):
            return _multiplicity(int(other), self)
        return NotImplemented

    def __pow__(self, n: int) -> "Rep":
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
            raise ValueError(f"tensor power must be a non-negative integer, got {n!r}")
        out = Scalar if self._G is None else Scalar(self._G)
        for _ in range(int(n)):
            out = out * self
        return out

    def __rshift__(self, other: "Rep") -> "HomRep":
        """``A >> B`` = Hom(A, B) = B (x) A*, vectorised as W.reshape(-1) with W of shape (B.size(), A.size())."""
        if not isinstance(other, Rep):
            return NotImplemented
        return HomRep(self, other)

    def __lshift__(self, other: "Rep") -> "HomRep":
        """``B << A`` = Hom(A, B)."""
        if not isinstance(other, Rep):
            return NotImplemented
        return HomRep(other, self)

    # ---- bases ----
    def equivariant_basis(self) -> torch.Tensor:
        """Orthonormal basis (size, k) of the invariant vectors of this rep (float64)."""
        from .blocks import invariant_blocks, assemble_invariant_basis
        return assemble_invariant_basis(self.size(), invariant_blocks(self))

    def equivariant_projector(self):
        """Lazy orthogonal projector onto the invariant subspace (see :class:`EquivariantProjector`)."""
        from .blocks import invariant_blocks
        from .projector import EquivariantProjector
        return EquivariantProjector(self.size(), invariant_blocks(self))

    # ---- identity ----
    def _key(self):
        comps, perm = self._layout()
        if len(comps) == 1 and perm is None:
            return comps[0][0]._key()  # a one-component sum equals its atom
        return (self._G, tuple(a for a, _ in comps), None if perm is None else tuple(perm.tolist()))

    def __eq__(self, other) -> bool:
        return isinstance(other, Rep) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        comps, perm = self._layout()
        if not comps:
            return "0"
        runs = []
        for a, _ in comps:
            if runs and runs[-1][0] == a:
                runs[-1][1] += 1
            else:
                runs.append([a, 1])
        s = "+".join((f"{n}{a!r}" if n > 1 else repr(a)) for a, n in runs)
        if perm is not None:
            s = f"Perm({s})"
        return s


def _multiplicity(n: int, rep: Rep) -> Rep:
    if n < 0:
        raise ValueError(f"multiplicity must be non-negative, got {n}")
    out = Rep([], None, rep._G)
    if n == 0:
        return out
    if isinstance(rep, DeferredRep):
        return DeferredRep(lambda G: n * rep(G), f"{n}*({rep!r})")
    comps, perm = rep._layout()
    if perm is None:
        if rep._G is None:
            return Rep([(a, None) for a, _ in comps] * n, None, None)
        size = rep.size()
        return Rep([(a, s + k * size) for k in range(n) for a, s in comps], None, rep._G)
    for _ in range(n):
        out = out + rep
    return out


def _unify(a: Rep, b: Rep, op: str) -> tuple[Rep, Rep]:
    """Bring two reps to a common group (binding unbound ones; for '*', different groups give the
    product group with each rep lifted to its factor)."""
    ga, gb = a._G, b._G
    if ga is None and gb is None:
        return a, b
    if ga is None:
        return a(gb), b
    if gb is None:
        return a, b(ga)
    if ga == gb:
        return a, b
    # reps of different groups: reps of the block product of their factors (each factor once), as emlp's
    # sums and products of reps of different groups are reps of G1 x G2. A new product lists its factors
    # in a canonical order (by name), so that reps combined in any order are reps of one group.
    factors = list(ga.factors)
    factors += [f for f in gb.factors if f not in factors]
    for g in (ga, gb):
        if isinstance(g, BlockProduct) and len(g.factors) == len(factors):
            return a._embed(g), b._embed(g)
    G = BlockProduct(*sorted(factors, key=lambda f: (f.name, repr(f.params))))
    return a._embed(G), b._embed(G)


def _factor_shifts(src: Group, G: "BlockProduct") -> list[tuple[int, int, int]]:
    """``[(lo, hi, shift)]``: the coordinates [lo, hi) of each factor of ``src`` move by ``shift`` in G."""
    offs = src.offsets if isinstance(src, BlockProduct) else (0, src.d)
    out = []
    for i, f in enumerate(src.factors):
        j = G.factors.index(f)
        out.append((offs[i], offs[i + 1], G.offsets[j] - offs[i]))
    return out


class Atom(Rep):
    """A non-sum representation: tensor product of primitives (canonicalised: pseudoscalar factors
    first and reduced mod 2, V* = V for orthogonal groups, trivial pseudoscalars dropped).

    Hashable and comparable: equal atoms have the same equivariant block bases.
    ``.rank`` = (p, q) numbers of V and V* factors, ``.pseudo`` = blocks carrying a sign(det) factor,
    ``.is_scalar``, ``.prims``, ``.dims`` (dimensions of the tensor factors).
    """

    _rpp_internal = True

    def __init__(self, G: Group | None, prims: Iterable[Prim]):
        self.prims = _canonical_prims(G, tuple(prims))
        super().__init__((), None, G)
        self._hash = hash((G, self.prims))

    def _layout(self):
        return ((self, 0 if self._G is not None else None),), None

    def size(self) -> int:
        return math.prod(p.dim for p in self.prims)

    @property
    def tensor_prims(self) -> tuple[Prim, ...]:
        return tuple(p for p in self.prims if p.kind != "P")

    @property
    def dims(self) -> tuple[int, ...]:
        return tuple(p.dim for p in self.tensor_prims)

    @property
    def rank(self) -> tuple[int, int]:
        return (sum(p.kind == "V" for p in self.prims), sum(p.kind == "Vd" for p in self.prims))

    @property
    def pseudo(self) -> tuple[tuple[int | None, int | None], ...]:
        return tuple((p.lo, p.hi) for p in self.prims if p.kind == "P")

    @property
    def is_scalar(self) -> bool:
        return len(self.prims) == 0

    def __call__(self, G: Group) -> "Atom":
        if self._bound_to(G):
            return self
        return Atom(G, (Prim(p.kind, 0, G.d) for p in self.prims))

    def dual(self) -> "Atom":
        return Atom(self._G, (p.dual() for p in self.prims))

    def _shift(self, G: Group, offset: int) -> "Atom":
        return Atom(G, (Prim(p.kind, p.lo + offset, p.hi + offset) for p in self.prims))

    def _remap(self, G: Group, shifts: list[tuple[int, int, int]]) -> "Atom":
        def move(p: Prim) -> Prim:
            for lo, hi, sh in shifts:
                if lo <= p.lo and p.hi <= hi:
                    return Prim(p.kind, p.lo + sh, p.hi + sh)
            raise ValueError(f"primitive {p!r} spans several factors")  # cannot happen for block products
        return Atom(G, (move(p) for p in self.prims))

    def _tensor(self, other: "Atom") -> "Atom":
        return Atom(self._G, self.prims + other.prims)

    def _rho(self, g: torch.Tensor) -> torch.Tensor:
        out = torch.ones(g.shape[:-2] + (1, 1), dtype=_DT)
        for p in self.prims:
            out = _bkron(out, p.rho(g))
        return out

    def _drho(self, A: torch.Tensor) -> torch.Tensor:
        n = self.size()
        out = torch.zeros(A.shape[:-2] + (n, n), dtype=_DT)
        tp = self.tensor_prims
        for i, p in enumerate(tp):
            m = torch.ones(A.shape[:-2] + (1, 1), dtype=_DT)
            for j, q in enumerate(tp):
                m = _bkron(m, q.drho(A) if i == j else torch.eye(q.dim, dtype=_DT).expand(A.shape[:-2] + (q.dim, q.dim)))
            out = out + m
        return out

    def _key(self):
        return (self._G, self.prims)

    def __eq__(self, other) -> bool:
        if isinstance(other, Atom):
            return self._G == other._G and self.prims == other.prims
        return Rep.__eq__(self, other)

    def __hash__(self) -> int:
        return self._hash

    def __lt__(self, other: "Atom") -> bool:
        return self.sort_key() < other.sort_key()

    def sort_key(self):
        """Canonical order: by size, then rank, then primitives."""
        return (self.size() if self._G is not None else 0, self.rank, tuple((p.kind, p.lo or 0, p.hi or 0) for p in self.prims))

    def __repr__(self) -> str:
        if not self.prims:
            return "Scalar"
        parts, tp = [], list(self.prims)
        i = 0
        while i < len(tp):
            j = i
            while j < len(tp) and tp[j] == tp[i]:
                j += 1
            s = repr(tp[i])
            if self._G is not None and tp[i].lo == 0 and tp[i].hi == self._G.d:
                s = {"V": "V", "Vd": "V*", "P": "P"}[tp[i].kind]
            parts.append(s if j - i == 1 else f"{s}^{j - i}")
            i = j
        return "⊗".join(parts)

    @property
    def key(self) -> str:
        """Stable string key (group generators digest + primitives) for the disk cache."""
        self._require_bound()
        return f"{self._G.key}|{self.prims!r}"


def _canonical_prims(G: Group | None, prims: tuple[Prim, ...]) -> tuple[Prim, ...]:
    for p in prims:
        if not isinstance(p, Prim):
            raise TypeError(f"expected Prim, got {type(p).__name__}")
        if G is not None:
            if p.lo is None or not (0 <= p.lo < p.hi <= G.d):
                raise ValueError(f"primitive {p!r} does not fit {G!r} acting on R^{G.d}")
    if G is not None and G.is_orthogonal:
        prims = tuple(Prim("V", p.lo, p.hi) if p.kind == "Vd" else p for p in prims)
    pseudo: dict = {}
    for p in prims:
        if p.kind == "P":
            pseudo[(p.lo, p.hi)] = pseudo.get((p.lo, p.hi), 0) ^ 1
    ps = []
    for (lo, hi), odd in sorted(pseudo.items(), key=lambda kv: (kv[0][0] or 0, kv[0][1] or 0)):
        if not odd:
            continue
        if G is not None:
            dg = G.discrete_generators
            if dg.shape[0] == 0 or bool((torch.linalg.det(dg[:, lo:hi, lo:hi]) > 0).all()):
                continue  # sign(det) is +1 on the whole group: trivial
        ps.append(Prim("P", lo, hi))
    return tuple(ps) + tuple(p for p in prims if p.kind != "P")


def _bkron(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Batched Kronecker product over the last two dims."""
    bs = torch.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    a = a.expand(bs + a.shape[-2:])
    b = b.expand(bs + b.shape[-2:])
    out = a[..., :, None, :, None] * b[..., None, :, None, :]
    return out.reshape(bs + (a.shape[-2] * b.shape[-2], a.shape[-1] * b.shape[-1]))


class DeferredRep(Rep):
    """An unbound compound rep (e.g. a tensor product of sums) whose layout is computed on binding."""

    _rpp_internal = True

    def __init__(self, build, name: str):
        self._build, self._name = build, name
        super().__init__((), None, None)

    def _layout(self):
        raise ValueError(f"{self!r} is not bound to a group; call it on one first, e.g. rep(O(3))")

    def __call__(self, G: Group) -> Rep:
        if not isinstance(G, Group):
            raise TypeError(f"a representation can only be bound to a Group, got {type(G).__name__}")
        return self._build(G)

    def _key(self):
        return ("Deferred", id(self))

    def __eq__(self, other) -> bool:
        return self is other

    def __hash__(self) -> int:
        return id(self)

    def __repr__(self) -> str:
        return self._name


class HomRep(Rep):
    """Hom(rep_in, rep_out) = rep_out (x) rep_in*, vectorised row-major: q = W.reshape(-1),
    W of shape (rep_out.size(), rep_in.size()). Its bases come from :func:`hom_blocks`."""

    _rpp_internal = True

    def __init__(self, rep_in: Rep, rep_out: Rep):
        if not isinstance(rep_in, Rep) or not isinstance(rep_out, Rep):
            raise TypeError("Hom needs two representations")
        rep_in, rep_out = _unify(rep_in, rep_out, "+")
        self.rep_in, self.rep_out = rep_in, rep_out
        self._cached_layout = None
        super().__init__((), None, rep_in._G)

    def _layout(self):
        if self._cached_layout is None:
            self._require_bound()
            r = self.rep_out * self.rep_in.dual()
            self._cached_layout = r._layout()
        return self._cached_layout

    def size(self) -> int:
        return self.rep_out.size() * self.rep_in.size()

    def __call__(self, G: Group) -> "HomRep":
        if not isinstance(G, Group):
            raise TypeError(f"a representation can only be bound to a Group, got {type(G).__name__}")
        if self._G is not None:
            return Rep.__call__(self, G)
        return HomRep(self.rep_in(G), self.rep_out(G))

    def dual(self) -> "HomRep":
        # (B (x) A*)* = B* (x) A = Hom(A*, B*), same layout
        return HomRep(self.rep_in.dual(), self.rep_out.dual())

    def equivariant_basis(self) -> torch.Tensor:
        """Orthonormal basis (out*in, k) of equivariant maps, columns are W.reshape(-1)."""
        from .blocks import hom_blocks, assemble_hom_basis
        self._require_bound()
        return assemble_hom_basis(self.rep_in.size(), self.rep_out.size(), hom_blocks(self.rep_in, self.rep_out))

    def equivariant_projector(self):
        from .blocks import hom_blocks, hom_to_invariant_blocks
        from .projector import EquivariantProjector
        self._require_bound()
        blocks = hom_blocks(self.rep_in, self.rep_out)
        return EquivariantProjector(self.size(), hom_to_invariant_blocks(self.rep_in.size(), blocks))

    def _key(self):
        return ("Hom", self.rep_in._key(), self.rep_out._key())

    def __eq__(self, other) -> bool:
        if isinstance(other, HomRep):
            return self._key() == other._key()
        return Rep.__eq__(self, other)

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return f"({self.rep_in!r} >> {self.rep_out!r})"


# ---- constructors ----------------------------------------------------------------------------
V: Atom = Atom(None, (Prim("V"),))
"""The base vector representation (unbound)."""
Scalar: Atom = Atom(None, ())
"""The trivial one-dimensional representation (unbound)."""
PseudoScalar: Atom = Atom(None, (Prim("P"),))
"""One-dimensional rep by sign(det g): -1 under reflections / odd permutations (unbound)."""


def T(p: int, q: int = 0, G: Group | None = None) -> Rep:
    """Tensor rep V^{(x)p} (x) V*^{(x)q}, bound to G if given."""
    for x in (p, q):
        if not isinstance(x, (int, np.integer)) or isinstance(x, bool) or x < 0:
            raise ValueError(f"tensor ranks must be non-negative integers, got {(p, q)}")
    a = Atom(None, (Prim("V"),) * int(p) + (Prim("Vd"),) * int(q))
    return a if G is None else a(G)


def BlockV(G: Group, block: int) -> Atom:
    """The vector rep on the group's invariant coordinate block ``G.blocks[block]``
    (for a product group: factor ``block``'s base space if the factors are plain groups)."""
    if not isinstance(G, Group):
        raise TypeError(f"BlockV needs a Group, got {type(G).__name__}")
    if not 0 <= block < len(G.blocks):
        raise ValueError(f"{G!r} has {len(G.blocks)} blocks, no block {block}")
    lo, hi = G.blocks[block]
    return Atom(G, (Prim("V", lo, hi),))


def bind(rep: Rep, G: Group) -> Rep:
    """Same as ``rep(G)``."""
    return rep(G)


def _lambert_w(ch: int, d: int) -> int:
    """Largest x with (x + 1) d^x <= ch (emlp's lambertW)."""
    r = 0
    while (r + 1) * d ** r <= ch:
        r += 1
    return r - 1


def uniform_rep(ch: int, group: Group, max_rank: int | None = None) -> Rep:
    """emlp's channel allocation: a sum of tensors T(p, q) with total dimension ``ch``, spreading the
    channels evenly over the tensor ranks (each pass allocates d^(r - k) copies of rank k for k <= r, with
    r the largest rank that fits, until the channels are used up). For non-orthogonal groups rank-r
    tensors are split over T(k, r-k) binomially (deterministically, unlike emlp's random remainder).
    ``max_rank`` caps the rank (leftover channels go to lower ranks). Returned sorted by rank."""
    if not isinstance(group, Group):
        raise TypeError(f"uniform_rep needs a Group, got {type(group).__name__}")
    if not isinstance(ch, (int, np.integer)) or ch < 1:
        raise ValueError(f"ch must be a positive integer, got {ch!r}")
    d = group.d
    Ns: dict[int, int] = {}
    left = int(ch)
    while left > 0:
        r = _lambert_w(left, d)
        if max_rank is not None:
            r = min(r, int(max_rank))
        for k in range(r + 1):
            Ns[k] = Ns.get(k, 0) + d ** (r - k)
        left -= (r + 1) * d ** r
        if d == 1 and r == 0 and left > 0:
            Ns[0] += left - 0
            left = 0
    out = Rep([], None, group)
    for r in sorted(Ns):
        n = Ns[r]
        if n == 0:
            continue
        if group.is_orthogonal or r == 0:
            out = out + n * T(r, 0, group)
            continue
        # binomial split of n rank-r tensors into T(k, r-k)
        weights = [math.comb(r, k) for k in range(r + 1)]
        base = [n * w // 2 ** r for w in weights]
        rest = n - sum(base)
        order = sorted(range(r + 1), key=lambda k: (-weights[k], k))
        for k in order[:rest]:
            base[k] += 1
        for k in range(r + 1):
            if base[k]:
                out = out + base[k] * T(k, r - k, group)
    return out
