"""Properties of the matrix groups in rpp.groups."""
import pytest
import torch

from rpp.groups import (D, GL, O, S, SL, SO, SO13, Z, BlockProduct, DirectProduct, Embed, Group, Lorentz, O2eR3,
                        SO2eR3, Trivial)
from tests.zoo import GROUPS



@pytest.mark.parametrize("name,G", GROUPS, ids=[n for n, _ in GROUPS])
def test_generators_and_samples(name, G):
    d = G.d
    assert G.discrete_generators.dtype == torch.float64 and G.discrete_generators.shape[1:] == (d, d)
    assert G.lie_algebra.dtype == torch.float64 and G.lie_algebra.shape[1:] == (d, d)
    g = G.samples(16, generator=0)
    assert g.shape == (16, d, d) and g.dtype == torch.float64
    assert torch.allclose(G.samples(5, generator=3), G.samples(5, generator=3))
    assert (torch.linalg.det(g).abs() > 1e-6).all()
    if G.is_orthogonal:
        assert torch.allclose(g @ g.transpose(1, 2), torch.eye(d, dtype=torch.float64).expand_as(g), atol=1e-10)
    if G.is_permutation:
        assert ((g == 0) | (g == 1)).all() and (g.sum(1) == 1).all()
    # hashable, comparable, readable
    assert hash(G) == hash(G) and G == G and {G: 1}[G] == 1
    assert isinstance(repr(G), str) and repr(G)


def test_families_conventions():
    assert repr(O(3)) == "O(3)" and O(3) == O(3) and O(3) != SO(3) and hash(O(3)) == hash(O(3))
    assert O(3) != O(4)
    assert Z(5).d == 5 and S(5).d == 5 and D(6).d == 2 and SO13().d == 4 and Lorentz().d == 4
    assert Trivial(4).d == 4 and SO2eR3().d == 3 and O2eR3().d == 3
    assert Z(4).is_permutation and S(4).is_permutation and not D(4).is_permutation and not O(3).is_permutation
    assert O(3).is_orthogonal and D(5).is_orthogonal and not SL(3).is_orthogonal and not SO13().is_orthogonal
    assert not GL(2).is_orthogonal
    g = SL(3).samples(8, generator=1)
    assert torch.allclose(torch.linalg.det(g), torch.ones(8, dtype=torch.float64), atol=1e-9)
    eta = torch.diag(torch.tensor([-1.0, 1, 1, 1], dtype=torch.float64))
    for L in Lorentz().samples(8, generator=2):
        assert torch.allclose(L.T @ eta @ L, eta, atol=1e-8)
    # SO(n) samples have det +1, O(n) reach det -1
    assert torch.allclose(torch.linalg.det(SO(3).samples(8)), torch.ones(8, dtype=torch.float64))
    assert (torch.linalg.det(O(3).samples(64, generator=0)) < 0).any()
    # SO2eR3 fixes the z axis
    g = SO2eR3().samples(4)
    assert torch.allclose(g[:, 2], torch.tensor([0, 0, 1.0], dtype=torch.float64).expand(4, 3))


def test_product_and_embed():
    G = BlockProduct(Z(2), SO(3))
    assert G.d == 5 and G.factors == (Z(2), SO(3))
    assert G.blocks == ((0, 2), (2, 5)) and G == BlockProduct(Z(2), SO(3)) and G != BlockProduct(SO(3), Z(2))
    G3 = BlockProduct(BlockProduct(Z(2), SO(3)), O(2))
    assert G3.factors == (Z(2), SO(3), O(2)) and G3.d == 7
    g = G.samples(4)
    assert torch.all(g[:, :2, 2:] == 0) and torch.all(g[:, 2:, :2] == 0)
    E = Embed(SO(2), 4, [1, 3])
    g = E.samples(3)
    assert torch.allclose(g[:, 0, 0], torch.ones(3, dtype=torch.float64)) and E.d == 4
    assert SO2eR3() == Embed(SO(2), 3, slice(2))


def test_custom_group_from_generators():
    h = torch.tensor([[0.0, 1.0], [1.0, 0.0]])
    G = Group.from_generators(discrete=h[None], name="Swap")
    assert G.d == 2 and G.is_permutation and repr(G) == "Swap"
    G2 = Group.from_generators(discrete=-h[None], name="Swap")
    assert G != G2  # same name, different generators
    L = Group.from_generators(lie_algebra=torch.tensor([[[0.0, -1.0], [1.0, 0.0]]]), name="Rot")
    assert L.is_orthogonal and L.samples(2).shape == (2, 2, 2)


@pytest.mark.parametrize("bad", [
    lambda: Group.from_generators(discrete=torch.zeros(2, 3)),                      # (M, d) ok-ish? 2x3 not square
    lambda: Group.from_generators(discrete=torch.zeros(1, 2, 3)),
    lambda: Group.from_generators(discrete=torch.eye(2)[None], lie_algebra=torch.zeros(1, 3, 3)),
    lambda: Group.from_generators(),
    lambda: Group.from_generators(discrete=torch.eye(3)[None], blocks=[2, 2]),
    lambda: Group.from_generators(discrete=torch.ones(1, 3, 3), blocks=[1, 2]),
    lambda: S(0), lambda: SO(2.5), lambda: Embed(SO(2), 3, [0, 5]),
    lambda: Group.from_generators(discrete=torch.full((1, 2, 2), float("nan"))),
])
def test_bad_groups(bad):
    with pytest.raises(ValueError):
        bad()


def test_bad_types():
    with pytest.raises(TypeError):
        Embed("SO(2)", 3, slice(2))
    with pytest.raises(TypeError):
        BlockProduct(SO(2), 3)
    with pytest.raises(TypeError):
        DirectProduct(SO(2), 3)


def test_cyclic_rotation_group_and_constraint_count():
    """emlp's C(k): rotations of the plane by 2 pi / k, order k; num_constraints counts the generators."""
    import math

    from rpp.groups import C, D, SO, Z

    G = C(6)
    (R,) = G.discrete_generators
    assert torch.allclose(torch.linalg.matrix_power(R, 6), torch.eye(2, dtype=R.dtype), atol=1e-12)
    assert not torch.allclose(torch.linalg.matrix_power(R, 3), torch.eye(2, dtype=R.dtype))
    assert math.isclose(float(torch.atan2(R[1, 0], R[0, 0])), 2 * math.pi / 6)
    assert torch.equal(C(4).discrete_generators[0], D(4).discrete_generators[0])  # exact entries
    assert C(6).num_constraints() == 1 and D(4).num_constraints() == 2 and SO(3).num_constraints() == 3
    assert Z(5).num_constraints() == 1
