"""Exact invariant bases of atoms: the nullspace of (rho(h) - I) for discrete generators h and
drho(A) for Lie algebra generators A.

Three methods, picked by :func:`invariant_basis` (``method='auto'``):

* ``orbit``: every active generator acts by a signed permutation (permutation groups, mirrors,
  pseudoscalars): invariants are signed orbit indicators of index tuples -- exact, O(D).
* ``dense``: eigendecomposition of C^T C in float64 for D <= ``DENSE_MAX``.
* ``iterative``: LOBPCG on the matrix-free C^T C, applying rho as a Kronecker product factor by factor;
  raises :class:`SolverError` if it does not converge with a clear spectral gap.

Bases are canonicalised (reduced row echelon form of the subspace, then ordered Gram-Schmidt with the
pivot entries positive), so a subspace always gives the same basis, ordering and sign; verified
against the constraints before they are returned.
"""
from __future__ import annotations

import numpy as np
import torch

from .representation import Atom

__all__ = ["SolverError", "invariant_basis", "solve_atom", "constraint_residual", "canonicalize_basis", "sparsify_basis",
           "DENSE_MAX"]

_DT = torch.float64
DENSE_MAX = 2500
"""Largest atom dimension solved by dense eigendecomposition (larger ones: iterative)."""


class SolverError(RuntimeError):
    """The nullspace could not be determined reliably (no convergence or no clear spectral gap)."""


# ---- the constraints of an atom, factor by factor --------------------------------------------
def _actions(atom: Atom):
    """Active constraints: discrete [(mats, sign)] and Lie [[(axis, mat)]], mats per tensor factor."""
    G = atom.G
    tp = atom.tensor_prims
    disc = []
    for h in G.discrete_generators:
        sign = 1.0
        for p in atom.prims:
            if p.kind == "P":
                sign *= float(p.rho(h).item())
        mats = [p.rho(h) for p in tp]
        trivial = sign == 1.0 and all(torch.equal(m, torch.eye(m.shape[0], dtype=_DT)) for m in mats)
        if not trivial:
            disc.append((mats, sign))
    lie = []
    for A in G.lie_algebra:
        terms = [(i, p.drho(A)) for i, p in enumerate(tp) if p.block(A).abs().max() > 0]
        if terms:
            lie.append(terms)
    return disc, lie


def _apply(mats, X: torch.Tensor, dims, transpose: bool = False) -> torch.Tensor:
    """Apply kron(mats) (mats[i] or None=identity per tensor factor) to X (D, n)."""
    n = X.shape[1]
    Y = X.reshape(*dims, n)
    for i, m in enumerate(mats):
        if m is None:
            continue
        Y = torch.movedim(torch.tensordot(m.T if transpose else m, Y, dims=([1], [i])), 0, i)
    return Y.reshape(-1, n)


def _disc_op(mats, sign, X, dims, transpose=False):
    return sign * _apply(mats, X, dims, transpose) - X


def _lie_op(terms, X, dims, transpose=False):
    out = torch.zeros_like(X)
    for i, m in terms:
        mm = [None] * len(dims)
        mm[i] = m
        out = out + _apply(mm, X, dims, transpose)
    return out


def constraint_residual(atom: Atom, Q: torch.Tensor) -> float:
    """max over constraints of max |C Q| (scaled by the generator norm), for a basis Q (D, k)."""
    if Q.shape[1] == 0:
        return 0.0
    disc, lie = _actions(atom)
    dims = atom.dims
    r = 0.0
    for mats, sign in disc:
        r = max(r, float(_disc_op(mats, sign, Q, dims).abs().max()))
    for terms in lie:
        scale = 1.0 + sum(float(m.abs().max()) for _, m in terms)
        r = max(r, float(_lie_op(terms, Q, dims).abs().max()) / scale)
    return r


# ---- canonical form --------------------------------------------------------------------------
def _column_echelon(Q: torch.Tensor, tol: float) -> torch.Tensor:
    """The reduced row echelon form (k, D) of Q^T (pivot columns in index order), for Q (D, k) of rank k."""
    D, k = Q.shape
    R = Q.T.clone()  # (k, D)
    r = 0
    # Find pivot columns in order; vectorised candidate search to skip empty columns quickly.
    col = 0
    while r < k and col < D:
        sub = R[r:, col:]
        colmax = sub.abs().amax(0)
        nz = torch.nonzero(colmax > tol)
        if nz.numel() == 0:
            break
        col = col + int(nz[0])
        rows = R[r:, col].abs()
        i = r + int(torch.argmax(rows))
        if i != r:
            R[[r, i]] = R[[i, r]]
        R[r] = R[r] / R[r, col]
        others = torch.arange(k) != r
        R[others] -= R[others, col:col + 1] * R[r:r + 1]
        r += 1
        col += 1
    if r < k:
        raise SolverError(f"basis of rank {r} < {k} columns during canonicalisation")
    return R


def canonicalize_basis(Q: torch.Tensor, tol: float = 1e-7) -> torch.Tensor:
    """Canonical orthonormal basis of span(Q): reduced row echelon form of Q^T (pivot columns in
    index order), then Gram-Schmidt in that order with each pivot entry positive."""
    if Q.shape[1] == 0:
        return Q
    R = _column_echelon(Q, tol)
    Qc, Rr = torch.linalg.qr(R.T)
    s = torch.sign(torch.diagonal(Rr))
    s[s == 0] = 1
    Qc = Qc * s
    return Qc.contiguous()


def sparsify_basis(Q: torch.Tensor, tol: float = 1e-7) -> torch.Tensor:
    """A sparse basis (D, k) of span(Q), for looking at: the reduced column echelon form of Q (each column
    is 1 at its own pivot coordinate and 0 at the others'), entries below ``tol`` set to 0.

    emlp's ``sparsify_basis`` searches for an orthogonal rotation by gradient descent and rounds the
    result to 0 and +-1, which "can fail (even silently)"; this is exact and deterministic. For groups of
    (signed) permutations the columns are the orbits' indicators (entries 0 and +-1); the columns are not
    orthonormal (use :func:`canonicalize_basis` for an orthonormal one).

    Examples:
        >>> from rpp.groups import S
        >>> from rpp.reps import T
        >>> sparsify_basis(T(2)(S(3)).equivariant_basis()).T
        tensor([[1., 0., 0., 0., 1., 0., 0., 0., 1.],
                [0., 1., 1., 1., 0., 1., 1., 1., 0.]], dtype=torch.float64)
    """
    Q = torch.as_tensor(Q)
    if Q.ndim != 2:
        raise ValueError(f"sparsify_basis needs a basis of shape (D, k), got {tuple(Q.shape)}")
    if Q.shape[1] == 0:
        return Q.clone()
    S = _column_echelon(Q.to(torch.float64), tol).T.contiguous()
    S[S.abs() < tol] = 0.0
    return S.to(Q.dtype)


# ---- methods ---------------------------------------------------------------------------------
def _signed_perm(m: torch.Tensor):
    a = m.abs()
    if not (((a == 0) | (a == 1)).all() and (a.sum(0) == 1).all() and (a.sum(1) == 1).all()):
        return None
    mn = m.numpy()
    c = np.abs(mn).argmax(1)
    return c, mn[np.arange(len(c)), c]


def _components(n: int, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Connected components of an undirected graph: each node's label is the smallest node of its
    component (min-label propagation with pointer jumping; numpy only, so no scipy import)."""
    lab = np.arange(n)
    while True:
        low = np.minimum(lab[src], lab[dst])
        new = lab.copy()
        np.minimum.at(new, src, low)
        np.minimum.at(new, dst, low)
        while True:  # pointer jumping: follow labels to their roots
            jumped = new[new]
            if np.array_equal(jumped, new):
                break
            new = jumped
        if np.array_equal(new, lab):
            return lab
        lab = new


def _orbit(atom: Atom, disc):
    D = atom.size()
    perms = []
    for mats, sign in disc:
        col, sg = np.zeros(1, dtype=np.int64), np.full(1, sign)
        for m in mats:
            sp_ = _signed_perm(m)
            if sp_ is None:
                return None
            c, s = sp_
            col = (col[:, None] * len(c) + c[None, :]).reshape(-1)
            sg = (sg[:, None] * s[None, :]).reshape(-1)
        perms.append((col, sg))
    idx = np.arange(D)
    src, dst = [], []
    for col, sg in perms:  # q[i] = s(i) q[col(i)]: i+ ~ col(i)^s, i- ~ col(i)^-s
        neg = sg < 0
        src += [idx, idx + D]
        dst += [col + D * neg, col + D * (~neg)]
    src, dst = np.concatenate(src), np.concatenate(dst)
    lab = _components(2 * D, src, dst)
    lp, lm = lab[:D], lab[D:]
    valid = np.nonzero(lp != lm)[0]
    if valid.size == 0:
        return torch.zeros(D, 0, dtype=_DT)
    key = np.minimum(lp[valid], lm[valid])
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # orbits by smallest index
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    orb = rank[inv]
    first_idx = valid[first]  # smallest index of each (unsorted) orbit
    sign = np.where(lp[valid] == lp[first_idx[inv]], 1.0, -1.0)
    counts = np.bincount(orb, minlength=len(order))
    Q = np.zeros((D, len(order)))
    Q[valid, orb] = sign / np.sqrt(counts[orb])
    return torch.from_numpy(Q)


def _dense_op(atom: Atom, disc, lie) -> torch.Tensor:
    D, dims = atom.size(), atom.dims
    M = torch.zeros(D, D, dtype=_DT)
    eye = torch.eye(D, dtype=_DT)
    for mats, sign in disc:
        R = _disc_op(mats, sign, eye, dims)
        M += R.T @ R
    for terms in lie:
        L = _lie_op(terms, eye, dims)
        M += L.T @ L
    return M


def _dense(atom: Atom, disc, lie) -> torch.Tensor:
    M = _dense_op(atom, disc, lie)
    evals, evecs = torch.linalg.eigh(M)
    scale = max(1.0, float(evals[-1]))
    k = int((evals < 1e-9 * scale).sum())
    if k < len(evals) and float(evals[k]) < 1e-6 * scale:
        raise SolverError(f"no clear spectral gap for {atom!r}: eigenvalues {evals[max(0, k - 1):k + 2].tolist()}")
    return evecs[:, :k]


def _iterative(atom: Atom, disc, lie, block: int = 16, maxiter: int = 2000) -> torch.Tensor:
    from scipy.sparse.linalg import LinearOperator, lobpcg
    D, dims = atom.size(), atom.dims

    def matmat(X):
        X = torch.from_numpy(np.ascontiguousarray(np.asarray(X).reshape(D, -1), dtype=np.float64))
        out = torch.zeros_like(X)
        for mats, sign in disc:
            out += _disc_op(mats, sign, _disc_op(mats, sign, X, dims), dims, transpose=True)
        for terms in lie:
            out += _lie_op(terms, _lie_op(terms, X, dims), dims, transpose=True)
        return out.numpy()

    op = LinearOperator((D, D), matvec=matmat, matmat=matmat, dtype=np.float64)
    # norm bound for tolerances
    scale = 1.0
    for mats, sign in disc:
        scale += 4.0
    for terms in lie:
        scale += sum(float(torch.linalg.matrix_norm(m, 2)) for _, m in terms) ** 2
    rng = np.random.default_rng(0)
    b = block
    while b <= max(block, D // 5):
        X0 = rng.standard_normal((D, b))
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            evals, evecs = lobpcg(op, X0, largest=False, tol=1e-10 * scale, maxiter=maxiter)
        evals = np.asarray(evals)
        o = np.argsort(evals)
        evals, evecs = evals[o], evecs[:, o]
        null = evals < 1e-8 * scale
        k = int(null.sum())
        if k < b:
            if evals[k] < 1e-5 * scale:
                raise SolverError(f"iterative solver found no clear gap for {atom!r} (eigenvalue {evals[k]:.3g})")
            Q = torch.from_numpy(np.ascontiguousarray(evecs[:, :k]))
            Q, _ = torch.linalg.qr(Q)
            # refine: one Rayleigh-Ritz sweep is implicit; check residual
            res = np.linalg.norm(matmat(Q.numpy()), axis=0).max() if k else 0.0
            if res > 1e-7 * scale:
                raise SolverError(f"iterative solver did not converge for {atom!r} (residual {res:.3g})")
            return Q
        b *= 2
    raise SolverError(f"nullspace of {atom!r} (D={D}) is larger than the iterative solver's block limit; "
                      "use method='dense'")


def solve_atom(atom: Atom, method: str = "auto") -> tuple[torch.Tensor, str]:
    """Solve (no caching) for the canonical invariant basis (D, k) of a bound atom; returns (Q, method)."""
    if not isinstance(atom, Atom):
        raise TypeError(f"solve_atom needs an Atom, got {type(atom).__name__}")
    atom._require_bound()
    D = atom.size()
    disc, lie = _actions(atom)
    if not disc and not lie:
        return torch.eye(D, dtype=_DT), "trivial"
    Q, used = None, method
    if method in ("auto", "orbit") and not lie:
        Q = _orbit(atom, disc)
        used = "orbit"
        if Q is None and method == "orbit":
            raise ValueError(f"{atom!r}: the orbit method needs signed-permutation generators")
    if Q is None:
        if method == "auto":
            used = "dense" if D <= DENSE_MAX else "iterative"
        if used == "dense":
            Q = _dense(atom, disc, lie)
        elif used == "iterative":
            Q = _iterative(atom, disc, lie)
        else:
            raise ValueError(f"unknown method {method!r} (auto, orbit, dense, iterative)")
        Q = canonicalize_basis(Q)
    res = constraint_residual(atom, Q)
    if res > 1e-8:
        raise SolverError(f"basis of {atom!r} violates the constraints (residual {res:.3g})")
    return Q.contiguous(), used


def invariant_basis(atom: Atom, method: str = "auto") -> torch.Tensor:
    """Canonical orthonormal invariant basis (D, k) float64 of a bound atom, cached in memory and on disk."""
    from . import cache
    return cache.cached_basis(atom, method)
