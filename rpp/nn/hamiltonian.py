"""Hamiltonian dynamics of a learned energy (the HNN vector field)."""

from __future__ import annotations

from typing import Callable

import torch

__all__ = ["hamiltonian_dynamics"]


def hamiltonian_dynamics(H: Callable[[torch.Tensor], torch.Tensor], z: torch.Tensor,
                         create_graph: bool | None = None) -> torch.Tensor:
    r"""``dz/dt = J grad H(z)`` with ``z = (q, p)`` and ``J = [[0, I], [-I, 0]]``.

    Args:
        H: energy function, ``(*, 2n) -> (*,)`` (summed over the batch for the gradient).
        z: phase-space points ``(*, 2n)``.
        create_graph: keep the graph of the gradient so the dynamics can be trained through
            (default: whenever grad mode is on).

    Shape:
        - Input: ``(*, 2n)``
        - Output: ``(*, 2n)`` = ``(dH/dp, -dH/dq)``

    Examples::

        >>> H = lambda z: 0.5 * (z ** 2).sum(-1)
        >>> hamiltonian_dynamics(H, torch.tensor([[1.0, 0.0]]))
        tensor([[ 0., -1.]])
    """
    if create_graph is None:
        create_graph = torch.is_grad_enabled()
    with torch.enable_grad():
        if not z.requires_grad:
            z = z.detach().requires_grad_(True)
        energy = H(z).sum()
        (dH,) = torch.autograd.grad(energy, z, create_graph=create_graph)
    n = z.shape[-1] // 2
    return torch.cat([dH[..., n:], -dH[..., :n]], dim=-1)
