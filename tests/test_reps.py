"""Properties of representations: homomorphism, derivative, layout, algebra, bad input."""
import pytest
import torch

from rpp.groups import O, S, SL, SO, O2eR3, BlockProduct
from rpp.reps import BlockV, PseudoScalar, Scalar, T, V, hom_blocks, uniform_rep
from tests.zoo import GROUPS, LARGE, SMALL_REPS, MIRROR, SWAP, MUJOCO, ant_group

DT = torch.float64
CASES = [(gn, G, rn, r) for gn, G in GROUPS for rn, r in SMALL_REPS.items()
         if gn not in LARGE or rn in ("V", "Vd", "PV")]
IDS = [f"{gn}-{rn}" for gn, _, rn, _ in CASES]


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("RPP_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "rpp_cache"))


@pytest.mark.parametrize("gn,G,rn,r", CASES, ids=IDS)
def test_homomorphism(gn, G, rn, r):
    rep = r(G)
    g = G.samples(6, generator=1)
    a, b = g[:3], g[3:]
    Ra, Rb, Rab = rep.rho(a), rep.rho(b), rep.rho(a @ b)
    assert Ra.shape == (3, rep.size(), rep.size()) and Ra.dtype == DT
    scale = 1 + Ra.abs().max() * Rb.abs().max()
    assert (Rab - Ra @ Rb).abs().max() < 1e-10 * scale
    assert torch.allclose(rep.rho(torch.linalg.inv(a)), torch.linalg.inv(Ra), atol=1e-8 * float(scale))
    assert torch.allclose(rep.rho(torch.eye(G.d, dtype=DT)), torch.eye(rep.size(), dtype=DT))
    if G.is_orthogonal:
        eye = torch.eye(rep.size(), dtype=DT)
        assert torch.allclose(Ra @ Ra.transpose(1, 2), eye.expand_as(Ra), atol=1e-10)


@pytest.mark.parametrize("gn,G,rn,r", [c for c in CASES if c[1].lie_algebra.shape[0]],
                         ids=[i for c, i in zip(CASES, IDS) if c[1].lie_algebra.shape[0]])
def test_drho_is_derivative(gn, G, rn, r):
    rep = r(G)
    t = 1e-5
    for A in G.lie_algebra:
        fd = (rep.rho(torch.linalg.matrix_exp(t * A)) - rep.rho(torch.linalg.matrix_exp(-t * A))) / (2 * t)
        assert (fd - rep.drho(A)).abs().max() < 1e-7


def test_components_layout():
    G = O(3)
    rep = (2 * Scalar + V + PseudoScalar * V + V ** 2)(G)
    comps = rep.components()
    assert [c[1:] for c in comps] == [(0, 1), (1, 2), (2, 5), (5, 8), (8, 17)]
    assert comps[0][0].is_scalar and comps[2][0].rank == (1, 0) and comps[4][0].rank == (2, 0)
    assert comps[3][0].pseudo and not comps[2][0].pseudo and comps[3][0] != comps[2][0]
    assert comps[0][0] == comps[1][0] and hash(comps[0][0]) == hash(comps[1][0])
    # product of sums: scattered components, still a partition that transforms correctly
    prod = (Scalar + V)(G) * (Scalar + V)(G)
    with pytest.raises(ValueError):
        prod.components()
    g = G.samples(3)
    R = prod.rho(g)
    seen = torch.cat([idx for _, idx in prod.component_indices()])
    assert sorted(seen.tolist()) == list(range(16))
    for a, idx in prod.component_indices():
        assert torch.allclose(R[:, idx[:, None], idx[None, :]], a.rho(g))
    # the row-major Kronecker layout
    x, y = torch.randn(4, dtype=DT), torch.randn(4, dtype=DT)
    Rs = (Scalar + V)(G).rho(g[0])
    assert torch.allclose(R[0] @ torch.kron(x, y), torch.kron(Rs @ x, Rs @ y))


def test_hom_vectorisation_convention():
    G = SO(3)
    rep_in, rep_out = (Scalar + V + V ** 2)(G), (V + Scalar)(G)
    H = rep_in >> rep_out
    assert H == (rep_out << rep_in) and H.size() == 13 * 4
    Q = H.equivariant_basis()
    W = (Q @ torch.randn(Q.shape[1], dtype=DT)).reshape(4, 13)
    for g in G.samples(4):
        assert torch.allclose(W @ rep_in.rho(g), rep_out.rho(g) @ W, atol=1e-10)
    # rho of the Hom rep matches W -> rho_out W rho_in^-1
    g = G.samples(1)[0]
    Wv = torch.randn(4 * 13, dtype=DT)
    lhs = H.rho(g) @ Wv
    rhs = (rep_out.rho(g) @ Wv.reshape(4, 13) @ torch.linalg.inv(rep_in.rho(g))).reshape(-1)
    assert torch.allclose(lhs, rhs, atol=1e-10)


def test_duals_and_pseudoscalars():
    G = SL(3)
    g = G.samples(2)
    assert torch.allclose(V.T(G).rho(g), torch.linalg.inv(g).transpose(1, 2))
    assert V.T(G) == V.dual()(G) == T(0, 1, G) and V.T(G) != V(G)
    assert V.T(O(3)) == V(O(3))  # orthogonal: dual is the same rep
    assert (V.T * V)(SL(3)).size() == 9 and T(1, 1)(SL(3)).rank == (1, 1)
    # pseudoscalar: sign(det); -1 for reflections and odd permutations
    R = torch.diag(torch.tensor([-1.0, 1, 1], dtype=DT))
    assert PseudoScalar(O(3)).rho(R).item() == -1.0
    swap = S(3).discrete_generators[0]
    assert PseudoScalar(S(3)).rho(swap).item() == -1.0
    assert PseudoScalar(SO(3)).is_scalar and (PseudoScalar * PseudoScalar)(O(3)).is_scalar
    assert torch.allclose((PseudoScalar * V)(O(3)).rho(R), -R)
    assert (V * PseudoScalar)(O(3)) == (PseudoScalar * V)(O(3))


def test_algebra_and_binding():
    G = O(3)
    assert (V + V)(G) == (2 * V)(G) == (V * 2)(G) and (3 * V)(G).size() == 9
    assert (V ** 3)(G).size() == 27 and (V ** 0)(G).is_scalar and T(2, 0, G) == (V * V)(G)
    assert ((Scalar + V) ** 2)(G).size() == 16  # unbound product of sums binds lazily
    assert sum([V, V, Scalar])(G).size() == 7 and (0 * V)(G).size() == 0
    assert (5 * (Scalar + V) >> V * V)(G).size() == 20 * 9
    # mixing bound and unbound binds the unbound part
    assert (V(G) + Scalar).G == G and (Scalar + V(G)).size() == 4
    H = (V >> V)(G)
    assert H.rep_in == V(G) and H.size() == 9
    assert repr((2 * V + Scalar)(G))


def test_product_group_reps():
    G = BlockProduct(MIRROR, SWAP)
    PV = PseudoScalar(MIRROR) * V(SWAP)
    assert PV.G == G and PV.size() == 2
    lifted = PseudoScalar(MIRROR).lift(G, 0) * V(SWAP).lift(G, factor=1)
    assert lifted == PV
    g = G.samples(8, generator=0)
    sign = torch.sign(torch.linalg.det(g[:, :1, :1]))
    assert torch.allclose(PV.rho(g), sign[:, None, None] * g[:, 1:, 1:])
    assert V(G).size() == 3  # V of the product acts on the direct sum
    with pytest.raises(ValueError):
        V(SWAP).lift(G, 0)  # factor 0 is MIRROR
    # block reps of a custom group
    A = ant_group()
    assert [BlockV(A, i).size() for i in range(3)] == [4, 4, 2]
    h = A.discrete_generators[0]
    assert torch.allclose(BlockV(A, 2).rho(h), h[8:, 8:])


def test_uniform_rep():
    r = uniform_rep(384, O(3))
    counts = {}
    for a, s, e in r.components():
        counts[a.rank[0]] = counts.get(a.rank[0], 0) + 1
    assert counts == {0: 102, 1: 34, 2: 11, 3: 3} and r.size() == 384
    assert uniform_rep(128, O2eR3()).size() == 128
    r2 = uniform_rep(100, SL(3))
    assert r2.size() == 100 and any(a.rank[1] > 0 for a, _, _ in r2.components())
    assert uniform_rep(384, O(3), max_rank=1).size() == 384
    assert max(a.rank[0] for a, _, _ in uniform_rep(384, O(3), max_rank=1).components()) == 1


def test_mujoco_zoo_reps_sizes():
    sizes = {k: (a(G).size(), b(G).size()) for k, (G, a, b) in MUJOCO.items()}
    assert sizes == {"Hopper": (11, 3), "HalfCheetah": (17, 6), "Walker2d": (17, 6), "Swimmer": (8, 2),
                     "Ant": (27, 8), "Humanoid": (50, 17)}


@pytest.mark.parametrize("bad,exc", [
    (lambda: hom_blocks(V(O(3)), V(SO(3))), ValueError),  # reps of different groups: lift them first
    (lambda: V(3), TypeError),                          # binding to a non-group
    (lambda: V("O(3)"), TypeError),
    (lambda: -1 * V, ValueError),                       # negative multiplicity
    (lambda: V ** -1, ValueError),
    (lambda: T(-1), ValueError),
    (lambda: V(O(3))(SO(3)), ValueError),               # rebinding
    (lambda: V.size(), ValueError),                     # unbound has no size
    (lambda: V.rho(torch.eye(3)), ValueError),
    (lambda: V(O(3)).rho(torch.eye(2)), ValueError),    # wrong element shape
    (lambda: uniform_rep(10, "O(3)"), TypeError),
    (lambda: BlockV(O(3), 2), ValueError),
    (lambda: hom_blocks(V, V), ValueError),
])
def test_bad_input(bad, exc):
    with pytest.raises(exc):
        bad()


def test_emlp_style_rep_subclasses_are_refused_where_they_are_defined():
    """emlp documents custom reps as Rep subclasses with their own rho/size; rpp reads everything from
    atoms, so such a subclass would silently get a wrong size and an empty basis: it is refused, in one
    clear error, when the class is defined."""
    import pytest

    from rpp.reps import Rep

    with pytest.raises(TypeError, match="rpp reps are built from atoms"):
        class Custom(Rep):  # noqa: F841
            def rho(self, g):
                return g

            def size(self):
                return 3

    class Named(Rep):  # a subclass that only adds behaviour is fine
        def describe(self):
            return "named"
