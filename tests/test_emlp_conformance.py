"""emlp's conventions where rpp follows them: the product of groups, reps of several groups, emlp's other
groups, and its helpers (Vector, sparsify_basis, equivariance_error, a bilinear layer's W(x)).

The mixed-group tests are emlp's tests/product_groups_tests.py, ported: the same reps, elements given as
a dict {group: elements} as emlp's reps of product groups take them.
"""
import pytest
import torch

from rpp.groups import (O, S, SO, Z, BlockProduct, Cube, DirectProduct, DkeR3, O11, Parity, RubiksCube, Scaling,
                        SO11p, Sp, SU, TimeReversal, U, ZksZnxZn)
from rpp.nn import BiLinear
from rpp.reps import (Scalar, T, V, Vector, canonicalize_basis, equivariance_error, sparsify_basis,
                      uniform_rep)
from tests.test_solver import brute_force_nullspace

DT = torch.float64


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("RPP_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "rpp_cache"))


def rel_error(a, b):  # emlp's tests' rel_error
    return float((a - b).abs().mean() / (a.abs().mean() + b.abs().mean()).clamp_min(1e-300))


# ---- the product of groups ---------------------------------------------------------------------
def test_group_product_is_emlps_tensor_product_action():
    G = Z(2) * Z(2)
    assert isinstance(G, DirectProduct) and G.d == 4 and repr(G) == "Z(2)xZ(2)"
    h1, h2 = Z(2).discrete_generators[0], torch.eye(2, dtype=DT)
    assert torch.equal(G.discrete_generators[0], torch.kron(h1, h2))
    assert torch.equal(G.discrete_generators[1], torch.kron(h2, h1))
    H = V(G) >> V(G)
    assert H.equivariant_basis().shape[1] == 4 == brute_force_nullspace(H).shape[1]  # emlp: 4
    # the same abstract group on the direct sum: Hom(V, V) of R^2 + R^2 has dimension 6
    B = BlockProduct(Z(2), Z(2))
    assert B.d == 4 and (V(B) >> V(B)).equivariant_basis().shape[1] == 6
    # a continuous factor: SO(2) x Z(3) acts on R^6 by kron(rotation, shift)
    G = SO(2) * Z(3)
    g = G.samples(3, generator=0)
    assert torch.allclose(g @ g.transpose(1, 2), torch.eye(6, dtype=DT).expand(3, 6, 6), atol=1e-12)
    assert (V(G) >> V(G)).equivariant_basis().shape[1] == brute_force_nullspace(V(G) >> V(G)).shape[1]


def test_block_product_elements_from_factors():
    G = BlockProduct(SO(3), S(5))
    g1, g2 = SO(3).samples(4, generator=1), S(5).samples(4, generator=2)
    g = G.element({SO(3): g1, S(5): g2})
    assert g.shape == (4, 8, 8) and torch.equal(g[:, :3, :3], g1) and torch.equal(g[:, 3:, 3:], g2)
    assert torch.equal(G.element([g1, g2]), g)
    with pytest.raises(ValueError, match="needs elements of S"):
        G.element({SO(3): g1})


# ---- emlp's tests/product_groups_tests.py --------------------------------------------------------
PAIRS = [(SO(3), S(5)), (S(5), SO(3))]


def _samples(G1, G2, n=5):
    return {G1: G1.samples(n, generator=0), G2: G2.samples(n, generator=1)}


@pytest.mark.parametrize("G1,G2", PAIRS, ids=["SO3xS5", "S5xSO3"])
def test_symmetric_mixed_tensor(G1, G2):
    rep = T(2)(G1) * T(1)(G2)
    assert rep.size() == G1.d ** 2 * G2.d
    v = rep.equivariant_projector() @ torch.rand(rep.size(), dtype=DT)
    # invariants: T2 of SO(3) (1) (x) V of S(5) (1); T2 of S(5) (2) (x) V of SO(3) (none)
    assert (rep >> Scalar(rep.G)).equivariant_basis().shape[1] == (1 if G1 == SO(3) else 0)
    gv = rep.rho(_samples(G1, G2)) @ v
    assert rel_error(gv, v.expand_as(gv)) < 3e-5


@pytest.mark.parametrize("G1,G2", PAIRS, ids=["SO3xS5", "S5xSO3"])
def test_symmetric_mixed_tensor_sum(G1, G2):
    rep = T(2)(G1) * T(1)(G2) + 2 * T(0)(G1) * T(2)(G2) + T(1)(G1) + T(1)(G2)
    d1, d2 = G1.d, G2.d
    assert rep.size() == d1 * d1 * d2 + 2 * d2 * d2 + d1 + d2 and isinstance(rep.G, BlockProduct)
    v = rep.equivariant_projector() @ torch.rand(rep.size(), dtype=DT)
    gv = rep.rho(_samples(G1, G2)) @ v
    assert rel_error(gv, v.expand_as(gv)) < 3e-5


@pytest.mark.parametrize("G1,G2", PAIRS, ids=["SO3xS5", "S5xSO3"])
def test_symmetric_mixed_products(G1, G2):
    n = 5
    rep1 = (T(0) + 2 * T(1) + T(2))(G1)
    rep2 = (T(0) + T(1))(G2)
    rep = rep2 * rep1.T
    v = rep.equivariant_projector() @ torch.rand(rep.size(), dtype=DT)
    W = v.reshape(rep2.size(), rep1.size())
    x = torch.rand(n, rep1.size(), dtype=DT)
    s = _samples(G1, G2, n)
    ring, routg = rep1.rho(s[G1]), rep2.rho(s[G2])
    Wgx = (ring @ x[..., None])[..., 0] @ W.T
    gWx = (routg @ (x @ W.T)[..., None])[..., 0]
    assert rel_error(Wgx, gWx) < 1e-5
    gv = rep.rho(s) @ v
    assert rel_error(gv, v.expand_as(gv)) < 3e-5


@pytest.mark.parametrize("G1,G2", PAIRS, ids=["SO3xS5", "S5xSO3"])
def test_equivariant_matrix(G1, G2):
    n = 5
    repin = T(2)(G2) + 3 * T(0)(G1) + T(1)(G2) + 2 * T(2)(G1) * T(1)(G2)
    repout = T(1)(G1) + T(2)(G1) * T(0)(G2) + T(1)(G1) * T(1)(G2) + T(0)(G1) + T(2)(G1) * T(1)(G2)
    repW = repout * repin.T
    W = torch.rand(repout.size(), repin.size(), dtype=DT)
    W = (repW.equivariant_projector() @ W.reshape(-1)).reshape(W.shape)
    assert W.abs().max() > 1e-3
    x = torch.rand(n, repin.size(), dtype=DT)
    s = _samples(G1, G2, n)
    ring, routg = repin.rho(s), repout.rho(s)
    Wgx = (ring @ x[..., None])[..., 0] @ W.T
    gWx = (routg @ (x @ W.T)[..., None])[..., 0]
    assert rel_error(Wgx, gWx) < 3e-5
    assert equivariance_error(W, repin, repout) < 1e-8


def test_reps_of_a_block_product_and_of_its_factors_combine():
    G = BlockProduct(S(5), SO(3))
    a = T(1)(SO(3)) * T(1)(S(5))
    assert a.G == G and (a + T(1)(S(5))).G == G  # no third factor for a group already in the product
    # reps combined in any order are reps of one group: its factors in a canonical order (by name)
    b = T(1)(S(5)) * T(1)(SO(3))
    assert b.G == G and b.size() == a.size() and not torch.equal(b.rho(G.samples(1))[0], a.rho(G.samples(1))[0])
    assert (T(1)(S(5)) + T(1)(SO(3))).G == G
    g = G.samples(3, generator=0)
    assert torch.allclose(V(G).rho(g), G.element({SO(3): g[:, 5:, 5:], S(5): g[:, :5, :5]}))
    with pytest.raises(ValueError, match="different groups"):
        equivariance_error(torch.zeros(3, 5, dtype=DT), V(S(5)), V(SO(3)))


# ---- emlp's other groups -------------------------------------------------------------------------
KNOWN = [
    ("Sp(2): the symplectic form", Sp(2), T(0, 2), 1),
    ("Sp(1) = SL(2): the area form", Sp(1), T(0, 2), 1),
    ("Scaling: every matrix (g W g^-1 = W)", Scaling(3), T(1, 1), 9),
    ("Scaling: no invariant T2", Scaling(3), T(2), 0),
    ("SO+(1,1): metric and area form", SO11p(), T(0, 2), 2),
    ("O(1,1): the metric", O11(), T(0, 2), 1),
    ("Parity fixes time", Parity(), V, 1),
    ("TimeReversal fixes space", TimeReversal(), V, 3),
    ("Cube: one orbit of faces", Cube(), V, 1),
    ("Cube: faces, opposite faces, adjacent faces", Cube(), T(2), 3),
    ("Rubik's cube: corner and edge facelets", RubiksCube(), V, 2),
    ("Z4 x| (Z3 x Z3): one orbit of pixels", ZksZnxZn(4, 3), V, 1),
    ("Z2 x| (Z3 x Z3)", ZksZnxZn(2, 3), V, 1),
    ("D(3) on R^3: the z axis", DkeR3(3), V, 1),
]


@pytest.mark.parametrize("name,G,r,k", KNOWN, ids=[k[0] for k in KNOWN])
def test_emlp_groups_known_invariants(name, G, r, k):
    rep = r(G)
    Q = rep.equivariant_basis()
    assert Q.shape[1] == k == brute_force_nullspace(rep).shape[1]


def test_emlp_groups_preserve_their_forms():
    J = torch.zeros(4, 4, dtype=DT)
    J[:2, 2:], J[2:, :2] = torch.eye(2, dtype=DT), -torch.eye(2, dtype=DT)
    g = Sp(2).samples(6, generator=0)
    assert torch.allclose(g.transpose(1, 2) @ J @ g, J.expand_as(g), atol=1e-10)
    assert Sp(3).lie_algebra.shape == (21, 6, 6)
    eta = torch.diag(torch.tensor([-1.0, 1.0], dtype=DT))
    for G in (SO11p(), O11()):
        g = G.samples(6, generator=0)
        assert torch.allclose(g.transpose(1, 2) @ eta @ g, eta.expand_as(g), atol=1e-10)
    g = Scaling(3).samples(4, generator=0)
    assert torch.allclose(g, g[:, :1, :1] * torch.eye(3, dtype=DT)) and (g[:, 0, 0] > 0).all()
    # the Rubik's cube: six quarter turns of order 4, each moving 20 facelets
    for h in RubiksCube().discrete_generators:
        assert torch.equal(torch.linalg.matrix_power(h, 4), torch.eye(48, dtype=DT))
        assert int((torch.diagonal(h) == 0).sum()) == 20
    assert len(_closure(Cube().discrete_generators)) == 24  # the cube's rotation group
    with pytest.raises(ValueError, match="k = 2 or 4"):
        ZksZnxZn(3, 3)


def _closure(gens):
    """Every element of the finite group the generators generate (breadth first)."""
    seen = {tuple(torch.eye(gens.shape[-1], dtype=DT).reshape(-1).tolist())}
    frontier = [torch.eye(gens.shape[-1], dtype=DT)]
    while frontier:
        new = []
        for g in frontier:
            for h in gens:
                k = tuple((g @ h).reshape(-1).tolist())
                if k not in seen:
                    seen.add(k)
                    new.append(g @ h)
        frontier = new
    return seen


@pytest.mark.parametrize("fn", [U, SU])
def test_complex_groups_say_why_not(fn):
    with pytest.raises(NotImplementedError, match="complex groups are not supported"):
        fn(2)


# ---- helpers ---------------------------------------------------------------------------------
def test_vector_is_v():
    assert Vector is V and Vector(O(3)).size() == 3


def test_sparsify_basis():
    Q = T(2)(S(4)).equivariant_basis()
    Sq = sparsify_basis(Q)
    assert Sq.shape == Q.shape and set(Sq.unique().tolist()) <= {0.0, 1.0}
    assert torch.allclose(canonicalize_basis(Sq), canonicalize_basis(Q), atol=1e-10)  # the same span
    Q = (V >> V)(SO(3)).equivariant_basis()
    assert torch.allclose(sparsify_basis(Q)[:, 0], torch.eye(3, dtype=DT).reshape(-1))
    assert sparsify_basis(torch.zeros(5, 0, dtype=DT)).shape == (5, 0)
    with pytest.raises(ValueError):
        sparsify_basis(torch.zeros(5, dtype=DT))


def test_equivariance_error_of_matrices_bases_and_models():
    G = O(3)
    rin, rout = (Scalar + V)(G), (V + T(2))(G)
    Q = (rin >> rout).equivariant_basis()
    assert equivariance_error(Q, rin, rout) < 1e-12  # a basis, as emlp's
    W = (Q @ torch.randn(Q.shape[1], dtype=DT)).reshape(rout.size(), rin.size())
    assert equivariance_error(W, rin, rout, G) < 1e-12
    assert equivariance_error(torch.randn(rout.size(), rin.size(), dtype=DT), rin, rout) > 0.1
    x = torch.randn(8, rin.size(), dtype=DT)
    assert equivariance_error(lambda t: t @ W.T, rin, rout, G, x) < 1e-12
    with pytest.raises(ValueError, match="expected a matrix"):
        equivariance_error(torch.zeros(3, 3, dtype=DT), rin, rout)
    with pytest.raises(ValueError, match="needs inputs"):
        equivariance_error(lambda t: t, rin, rout)


@pytest.mark.parametrize("rank", [1, None])
def test_bilinear_weight_matrix(rank):
    """A view of the bilinear layer as emlp's bilinear_weights: W(x) with layer(x) = W(x) x, and W(x)
    equivariant in x: W(g x) = rho_out(g) W(x) rho_in(g)^-1."""
    G = O(3)
    rep = uniform_rep(48, G)
    torch.manual_seed(0)
    bl = BiLinear(rep, rep, G, rank=rank, dtype=DT)
    x = torch.randn(3, 2, rep.size(), dtype=DT)
    W = bl.weight_matrix(x)
    assert W.shape == (3, 2, rep.size(), rep.size()) and W.abs().max() > 1e-3
    assert torch.allclose(bl(x), (W @ x[..., None])[..., 0], atol=1e-12)
    g = G.samples(1, generator=3)[0]
    R = rep.rho(g)
    Wg = bl.weight_matrix(x @ R.T)
    assert torch.allclose(Wg, R @ W @ R.T, atol=1e-10)  # O(3): rho^-1 = rho^T
