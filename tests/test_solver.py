"""The equivariant-basis solver: exactness, completeness, known dimensions, blocks, cache, determinism."""
import os
import subprocess
import sys
import textwrap

import pytest
import torch

from rpp.groups import O, S, SL, SO, SO13, Z, D, O2eR3, SO2eR3, Trivial, Lorentz
from rpp.reps import (PseudoScalar, Scalar, T, V, hom_blocks, invariant_blocks, canonicalize_basis, solve_atom,
                      SolverError, set_cache_dir, clear_memory_cache)
from rpp.reps import cache as rcache
from rpp.testing import assert_equivariant
from tests.zoo import GROUPS, LARGE, SMALL_REPS, PAPER, MUJOCO

DT = torch.float64
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("RPP_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "rpp_cache"))


def brute_force_nullspace(rep):
    """Dense nullspace of the stacked constraints of a (small) bound rep: by SVD, or for n > 800 by the
    eigenvectors of the Gram matrix sum C_i^T C_i (the tall SVD of a 48-dimensional group's Hom costs
    minutes; the constraints' nonzero singular values are far from 0 for the groups that large)."""
    G, n = rep.G, rep.size()
    C = [rep.rho(h) - torch.eye(n, dtype=DT) for h in G.discrete_generators]
    C += [rep.drho(A) for A in G.lie_algebra]
    if not C:
        return torch.eye(n, dtype=DT)
    if n > 800:
        gram = sum(c.T.to_sparse() @ c for c in C)  # the constraints of permutation groups are sparse
        w, U = torch.linalg.eigh(gram)
        return U[:, w < 1e-9 * max(1.0, float(w[-1]))]
    C = torch.cat(C)
    U, s, Vh = torch.linalg.svd(C, full_matrices=C.shape[0] < n)  # (not the (rows, rows) U of a tall C)
    s = torch.cat([s, torch.zeros(n - len(s), dtype=DT)]) if len(s) < n else s
    return Vh[s < 1e-8 * max(1.0, float(s[0]))].T


def check_basis(rep, Q, n_samples=4):
    assert Q.dtype == DT and Q.shape[0] == rep.size()
    assert torch.allclose(Q.T @ Q, torch.eye(Q.shape[1], dtype=DT), atol=1e-10)
    for g in rep.G.samples(n_samples, generator=5):
        R = rep.rho(g)
        if Q.shape[1]:
            assert (R @ Q - Q).norm(dim=0).max() < 1e-6 * (1 + R.abs().max())


HOM_CASES = [(gn, G, rn, r) for gn, G in GROUPS for rn, r in SMALL_REPS.items()
              if rn == "V" or (rn in ("mix", "T11") and G.d <= 5)]


@pytest.mark.parametrize("gn,G,rn,r", HOM_CASES, ids=[f"{c[0]}-{c[2]}" for c in HOM_CASES])
def test_hom_basis_exact_and_complete(gn, G, rn, r):
    rep_in = r(G)
    rep_out = (Scalar + V)(G) if gn in LARGE else (Scalar + PseudoScalar * V + V)(G)
    H = rep_in >> rep_out
    Q = H.equivariant_basis()
    check_basis(H, Q)
    B = brute_force_nullspace(H)
    assert Q.shape[1] == B.shape[1]
    assert torch.allclose(Q @ Q.T, B @ B.T, atol=1e-8)
    P = H.equivariant_projector()
    x = torch.randn(H.size(), 3, dtype=DT)
    assert torch.allclose(P @ x, Q @ (Q.T @ x), atol=1e-10)
    assert torch.allclose(P @ (P @ x), P @ x, atol=1e-10) and P.shape == (H.size(), H.size())
    assert torch.allclose(P.to_dense(), Q @ Q.T, atol=1e-10)
    assert torch.allclose(P @ x[:, 0].float(), (Q @ (Q.T @ x[:, 0])).float(), atol=1e-5)
    assert P.rank == Q.shape[1]


@pytest.mark.parametrize("name", list(PAPER))
def test_paper_reps_blocks_contract(name):
    G, rin, rout = PAPER[name]
    rep_in, rep_out = rin(G), rout(G)
    blocks = hom_blocks(rep_in, rep_out)
    total = 0
    W = torch.zeros(rep_out.size(), rep_in.size(), dtype=DT)
    for b in blocks:
        assert b.out_index.dtype == torch.long and b.basis.dtype == DT and b.k > 0
        mo, do = b.out_index.shape
        mi, di = b.in_index.shape
        assert b.basis.shape == (do, di, b.k) == (b.out_atom.size(), b.in_atom.size(), b.k)
        flat = b.basis.reshape(do * di, b.k)
        assert torch.allclose(flat.T @ flat, torch.eye(b.k, dtype=DT), atol=1e-10)
        c = torch.randn(mo, mi, b.k, dtype=DT)
        blk = torch.einsum("abk,ijk->aibj", c, b.basis)  # (mo, do, mi, di)
        W[b.out_index.reshape(-1)[:, None], b.in_index.reshape(-1)[None, :]] += blk.reshape(mo * do, mi * di)
        total += b.n_params
    assert_equivariant(lambda x: x @ W.T, rep_in, rep_out, G)
    if rep_in.size() * rep_out.size() <= 2000:
        assert total == brute_force_nullspace(rep_in >> rep_out).shape[1]
    inv = invariant_blocks(rep_out)
    bias = torch.zeros(rep_out.size(), dtype=DT)
    for b in inv:
        bias[b.index] += torch.randn(b.index.shape[0], b.k, dtype=DT) @ b.basis.T
    assert_equivariant(lambda x: bias.expand(x.shape[0], -1), rep_in, rep_out, G)


KNOWN = [
    ("S5 Hom(V2,V2)=Bell(4)", S(5), T(2) >> T(2), 15),
    ("S4 Hom(V2,V2)", S(4), T(2) >> T(2), 15),
    ("S3 Hom(V2,V2)", S(3), T(2) >> T(2), 14),   # partitions of 4 into <= 3 blocks
    ("SO3 V3 invariants", SO(3), T(3), 1),
    ("O3 V3 invariants", O(3), T(3), 0),
    ("O3 T2 invariants", O(3), T(2), 1),
    ("O3 T4 invariants", O(3), T(4), 3),
    ("SO3 T5", SO(3), T(5), 6),
    ("SO2eR3 V>>V", SO2eR3(), V >> V, 3),
    ("O2eR3 V>>V", O2eR3(), V >> V, 2),
    ("SO2 V>>V", SO(2), V >> V, 2),
    ("O3 P inv", O(3), PseudoScalar, 0),
    ("O3 P(x)V3", O(3), PseudoScalar * T(3), 1),
    ("SL3 T(1,1)", SL(3), T(1, 1), 1),
    ("SL3 T(3,0)", SL(3), T(3), 1),
    ("SL3 T(2,0)", SL(3), T(2), 0),
    ("SO13 T2", SO13(), T(2), 1),
    ("Lorentz T4", Lorentz(), T(4), 3),
    ("SO13 T4", SO13(), T(4), 4),
    ("Z4 T2", Z(4), T(2), 4),
    ("D4 V>>V", D(4), V >> V, 1),
    ("D6 T2 inv", D(6), T(2), 1),
    ("Trivial3 T2", Trivial(3), T(2), 9),
    ("S5 P", S(5), PseudoScalar, 0),
    ("S5 P(x)V2", S(5), PseudoScalar * T(2), 0),
    ("S2 P(x)V2", S(2), PseudoScalar * T(2), 2),  # e00-e11, e01-e10
]


@pytest.mark.parametrize("name,G,r,k", KNOWN, ids=[k[0] for k in KNOWN])
def test_known_dimensions(name, G, r, k):
    rep = r(G)
    Q = rep.equivariant_basis()
    assert Q.shape[1] == k
    check_basis(rep, Q)


def test_large_permutation_tensor_fast():
    import time
    t = time.time()
    Q = (T(3) >> T(3))(S(5)).equivariant_basis()
    assert Q.shape == (15625, 202)  # Bell(6) - 1 set partitions with <= 5 blocks
    assert time.time() - t < 10
    for g in S(5).samples(2, generator=0):  # apply kron(g, ..., g) factor by factor
        X = Q.reshape((5,) * 6 + (-1,))
        for ax in range(6):
            X = torch.movedim(torch.tensordot(g, X, dims=([1], [ax])), 0, ax)
        assert (X.reshape(Q.shape) - Q).abs().max() < 1e-12


@pytest.mark.parametrize("G,r", [(SO(3), T(4)), (SO13(), T(4)), (SL(3), T(2, 2)), (O(3), PseudoScalar * T(4))])
def test_methods_agree(G, r):
    a = r(G)
    Qd, _ = solve_atom(a, "dense")
    Qi, _ = solve_atom(a, "iterative")
    assert Qd.shape == Qi.shape
    assert torch.allclose(Qd @ Qd.T, Qi @ Qi.T, atol=1e-7)
    assert torch.allclose(Qd, Qi, atol=1e-6)  # same canonical basis


def test_orbit_equals_dense():
    for G, r in [(S(4), T(3)), (Z(4), PseudoScalar * T(2)), (D(4), T(3)), (MUJOCO["Swimmer"][0], T(2))]:
        a = r(G)
        Qo, m = solve_atom(a, "auto")
        assert m == "orbit"
        Qd, _ = solve_atom(a, "dense")
        assert torch.allclose(Qo, Qd, atol=1e-9)


def test_canonical_form_independent_of_input_basis():
    Q, _ = solve_atom(T(4)(O(3)), "dense")
    Rq, _ = torch.linalg.qr(torch.randn(Q.shape[1], Q.shape[1], dtype=DT))
    assert torch.allclose(canonicalize_basis(Q @ Rq), Q, atol=1e-10)
    with pytest.raises(SolverError):
        canonicalize_basis(torch.cat([Q[:, :1], Q[:, :1]], 1))


RUN = textwrap.dedent("""
    import sys, time, hashlib, torch
    torch.set_num_threads(1)
    t0 = time.time()
    from rpp.groups import O, S
    from rpp.reps import T, V, Scalar, uniform_rep, hom_blocks
    from rpp.reps import cache
    h = hashlib.sha256()
    G = O(3)
    r = uniform_rep(384, G)
    for rin, rout in [(r, r), ((5 * Scalar + 5 * V)(G), r)]:
        for b in hom_blocks(rin, rout):
            h.update(b.basis.numpy().tobytes())
    h.update((T(2) >> T(2))(S(5)).equivariant_basis().numpy().tobytes())
    print(h.hexdigest(), time.time() - t0, cache.stats["solved"], cache.stats["disk_hits"], cache.stats["rejected"])
""")


def _run(cache_dir, extra_env=None):
    env = dict(os.environ, RPP_CACHE_DIR=str(cache_dir), PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    env.update(extra_env or {})
    out = subprocess.run([sys.executable, "-c", RUN], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    digest, t, solved, hits, rejected = out.stdout.split()
    return digest, float(t), int(solved), int(hits), int(rejected)


def test_disk_cache_new_process_and_determinism(tmp_path):
    d1, t1, s1, h1, _ = _run(tmp_path / "c")
    assert s1 > 0 and h1 == 0
    files = list((tmp_path / "c").glob("*.npz"))
    assert len(files) == s1 and not list((tmp_path / "c").glob(".tmp-*"))
    d2, t2, s2, h2, _ = _run(tmp_path / "c")
    assert d2 == d1 and s2 == 0 and h2 == s1  # bit-identical, all from disk
    d3, _, s3, _, _ = _run(tmp_path / "other")  # fresh solve in another process: same bytes
    assert d3 == d1 and s3 == s1
    # corrupt one file (flip bytes), truncate another, and write a stale version into a third
    files = sorted(files, key=lambda p: p.stat().st_size)
    big = files[-1]
    raw = bytearray(big.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    raw[len(raw) // 2 + 9] ^= 0x0F
    big.write_bytes(bytes(raw))
    files[-2].write_bytes(files[-2].read_bytes()[:50])
    d4, _, s4, h4, rej4 = _run(tmp_path / "c")
    assert d4 == d1 and rej4 >= 2 and s4 >= 2
    d5, _, s5, _, rej5 = _run(tmp_path / "c")  # re-solved files were rewritten
    assert d5 == d1 and s5 == 0 and rej5 == 0


def test_cache_detects_wrong_but_wellformed_basis(tmp_path):
    """A file with a valid checksum but a basis that violates the constraints is rejected."""
    set_cache_dir(tmp_path)
    try:
        a = T(2)(SO(3))
        Q = a.equivariant_basis()
        clear_memory_cache()
        rcache._save(a, torch.eye(9, dtype=DT)[:, :1].contiguous())  # wrong basis, valid file
        before = rcache.stats["rejected"]
        Q2 = rcache.cached_basis(a)
        assert rcache.stats["rejected"] == before + 1 and torch.equal(Q2, Q)
        clear_memory_cache()
        assert torch.equal(rcache.cached_basis(a), Q)  # rewritten, loads fine
    finally:
        set_cache_dir(None)
        clear_memory_cache()


def test_cache_dir_override(tmp_path, monkeypatch):
    monkeypatch.setenv("RPP_CACHE_DIR", str(tmp_path / "env"))
    assert rcache.get_cache_dir() == tmp_path / "env"
    set_cache_dir(tmp_path / "api")
    try:
        assert rcache.get_cache_dir() == tmp_path / "api"
    finally:
        set_cache_dir(None)
    monkeypatch.delenv("RPP_CACHE_DIR")
    assert str(rcache.get_cache_dir()).endswith(os.path.join(".cache", "rpp"))


def test_assert_equivariant_catches_violations():
    G = O(3)
    rep_in, rep_out = (Scalar + V)(G), V(G)
    W = torch.randn(3, 4, dtype=DT)
    with pytest.raises(AssertionError):
        assert_equivariant(lambda x: x @ W.T, rep_in, rep_out, G)
    Q = (rep_in >> rep_out).equivariant_basis()
    We = (Q @ torch.randn(Q.shape[1], dtype=DT)).reshape(3, 4)
    err = assert_equivariant(lambda x: x @ We.T, rep_in, rep_out, G)
    assert err < 1e-12
    err32 = assert_equivariant(lambda x: x @ We.T.float(), rep_in, rep_out, G, dtype=torch.float32)
    assert err32 < 1e-4
