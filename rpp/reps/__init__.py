"""Representations of matrix groups and their equivariant bases (native PyTorch, float64, exact).

Building reps (emlp-style)::

    from rpp.groups import O, SO, S, Z, Reflection, SO2eR3
    from rpp.reps import V, Scalar, PseudoScalar, T, uniform_rep, hom_blocks, invariant_blocks
    G = O(3)
    rep_in, rep_out = (5 * Scalar + 5 * V)(G), (V ** 2)(G)
    Q = (rep_in >> rep_out).equivariant_basis()     # (rep_out.size() * rep_in.size(), k) orthonormal
    P = (rep_in >> rep_out).equivariant_projector() # lazy Q Q^T: P @ x, P.shape, P.to_dense()

``V`` base vector rep, ``Scalar``, ``PseudoScalar`` (sign(det g)), ``V.T`` / ``V.dual()`` dual,
``A + B`` direct sum (concatenated), ``3 * V`` multiplicity, ``A * B`` tensor product (row-major
Kronecker layout), ``V ** 2``, ``T(p, q)`` = V^p (x) V*^q, ``A >> B`` = ``B << A`` = Hom(A, B) =
B (x) A*, vectorised as ``W.reshape(-1)`` with W of shape (B.size(), A.size()). ``rep(G)`` binds.
Sums and tensor products of reps bound to *different* groups give reps of their block product
(``V(G1) * V(G2)`` and ``V(G1) + V(G2)`` are reps of ``BlockProduct(G1, G2)``, factors in a canonical
order, each acting on its own coordinate block; ``rep.rho({G1: g1, G2: g2})`` takes the factors'
elements as emlp does); ``rep.lift(BlockProduct(G1, G2), factor=i)`` views a rep of factor ``i`` as a
rep of the product (``G1 * G2`` is emlp's product acting on R^(d1 d2): ``V(G1 * G2)`` is one
d1 d2-dimensional rep, see :class:`rpp.groups.DirectProduct`); ``BlockV(G, i)`` is the vector rep on the group's i-th invariant
coordinate block (custom groups declare blocks with ``Group.from_generators(..., blocks=[4, 2])``).

Interface for rpp.nn
--------------------
1. ``rep.size()``; ``rep.rho(g)`` -> dense (size, size) float64 for g (d, d), batched for (n, d, d)
   (``rep.rho_dense`` is the same); ``rep.drho(A)`` likewise for Lie algebra elements.
2. ``rep.components()`` -> ``[(atom, start, stop)]`` in the rep's own order: ``x[..., start:stop]``
   transforms by ``atom`` (ValueError for tensor products of sums, whose components are scattered;
   ``rep.component_indices()`` -> ``[(atom, LongTensor index)]`` always works).
   Atoms (:class:`Atom`) are hashable and comparable (equal atoms => same block bases) and expose
   ``.size()``, ``.is_scalar`` (the group acts trivially), ``.rank`` = (p, q) numbers of V / V* factors,
   ``.pseudo`` (blocks carrying a sign(det) factor; empty if none), ``.dims`` and ``.prims``.
   Atoms are canonical: V* = V for orthogonal groups, PseudoScalar factors come first, are reduced mod
   2, and vanish when every group element has det > 0 (so PseudoScalar(SO(3)) is Scalar).
3. ``hom_blocks(rep_in, rep_out)`` -> list of :class:`HomBlock` with ``out_index`` LongTensor
   (m_out, d_out) (positions in rep_out of every copy of one out-atom), ``in_index`` (m_in, d_in),
   ``basis`` float64 (d_out, d_in, k) orthonormal as vectors of length d_out*d_in; every equivariant W
   (rep_out.size(), rep_in.size()) is uniquely
   ``W[out_index[a][:, None], in_index[b][None, :]] = sum_k c[a, b, k] * basis[:, :, k]`` over all
   blocks (free c of shape (m_out, m_in, k)), zero elsewhere; blocks with k = 0 are omitted; also
   ``.out_atom``, ``.in_atom``, ``.k``, ``.n_params``. ``invariant_blocks(rep)`` -> list of
   :class:`InvariantBlock` (``index`` (m, d), ``basis`` (d, k)): invariant vectors
   ``x[index[a]] = sum_k c[a, k] basis[:, k]`` (equivariant biases).
4. ``(rep_in >> rep_out).equivariant_basis()`` (dense, columns ordered by block then (a, b, k)) and
   ``.equivariant_projector()`` (:class:`EquivariantProjector`: ``P @ x`` for (size,) or (size, n),
   ``.shape``, ``.rank``, ``.to_dense()``), both built from the blocks.
5. ``uniform_rep(ch, G, max_rank=None)``: emlp's allocation of ``ch`` channels over tensor ranks
   (ch=384, O(3): 102 Scalar + 34 V + 11 V^2 + 3 V^3).

Solver and cache: see :mod:`rpp.reps.solver` (orbit / dense / iterative methods, canonical bases) and
:mod:`rpp.reps.cache` (memory + disk cache in ``$RPP_CACHE_DIR`` or ``~/.cache/rpp``; ``set_cache_dir``).
"""
from .representation import (Prim, Atom, Rep, HomRep, DeferredRep, V, Scalar, PseudoScalar, T, BlockV,
                             uniform_rep, bind)
from .solver import (SolverError, invariant_basis, solve_atom, constraint_residual, canonicalize_basis,
                     sparsify_basis)
from .equivariance import equivariance_error, scale_adjusted_equivariance_error
from .blocks import (HomBlock, InvariantBlock, hom_blocks, invariant_blocks, group_components,
                     assemble_hom_basis, assemble_invariant_basis)
from .projector import EquivariantProjector
from .cache import get_cache_dir, set_cache_dir, set_disk_cache, clear_memory_cache

Vector = V  # emlp's name for the base vector rep

__all__ = [
    "Prim", "Atom", "Rep", "HomRep", "DeferredRep", "V", "Vector", "Scalar", "PseudoScalar", "T", "BlockV",
    "uniform_rep", "bind", "SolverError", "invariant_basis", "solve_atom", "constraint_residual",
    "canonicalize_basis", "sparsify_basis", "equivariance_error",
    "scale_adjusted_equivariance_error", "HomBlock", "InvariantBlock", "hom_blocks", "invariant_blocks",
    "group_components", "assemble_hom_basis", "assemble_invariant_basis", "EquivariantProjector",
    "get_cache_dir", "set_cache_dir", "set_disk_cache", "clear_memory_cache",
]
