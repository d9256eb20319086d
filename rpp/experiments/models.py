"""Model choice by name, shared by the experiments: ``mlp``, ``emlp``, ``rpp``."""
from __future__ import annotations

from typing import Any

MODELS = ("mlp", "emlp", "rpp")


def build_model(name: str, rep_in: Any, rep_out: Any, group: Any, cfg: dict, hamiltonian: bool = False):
    """The network ``name`` with the experiment's width, depth and prior variances.

    RPP models take ``equiv_prior_var`` / ``basic_prior_var`` (and ``bilinear_prior_var``, if set); the
    MLP and EMLP are flat unless ``cfg["baseline_prior_var"]`` is set, which puts that prior on every
    parameter they have (linear weights, biases and EMLP's bilinear weights)."""
    from rpp import nn as rnn

    common = dict(ch=cfg["ch"], num_layers=cfg["num_layers"])
    # optional keys, for experiments that expose them (bilinear_rank 0: emlp's full family)
    baseline_var = cfg.get("baseline_prior_var")
    bilinear = {}
    if "bilinear_rank" in cfg:
        bilinear["bilinear_rank"] = cfg["bilinear_rank"] or None
    if name == "mlp":
        cls = rnn.MLPH if hamiltonian else rnn.MLP
        model = cls(rep_in, rep_out, group, **common, prior_var=baseline_var)
        if cfg.get("mlp_init") == "xavier":
            _xavier_(model)
        return model
    if name == "emlp":
        cls = rnn.EMLPH if hamiltonian else rnn.EMLP
        return cls(rep_in, rep_out, group, **common, **bilinear, equiv_prior_var=baseline_var,
                   bilinear_prior_var=baseline_var)
    if name == "rpp":
        cls = rnn.RPPEMLPH if hamiltonian else rnn.RPPEMLP
        model = cls(rep_in, rep_out, group, equiv_prior_var=cfg["equiv_prior_var"],
                    basic_prior_var=cfg["basic_prior_var"], bilinear_prior_var=cfg.get("bilinear_prior_var"),
                    **common, **bilinear)
        if cfg.get("rpp_init", "head") == "early":
            _early_mixed_init_(model)
        return model
    raise ValueError(f"unknown model {name!r}; choose one of {MODELS}")


def _xavier_(model) -> None:
    """objax's ``Linear`` initialisation (the original code's MLPs): xavier-normal weights, zero biases."""
    import torch

    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.Linear):
                torch.nn.init.xavier_normal_(m.weight)
                torch.nn.init.zeros_(m.bias)


def _early_mixed_init_(model) -> None:
    """The original's ``MixedEMLP`` before 24f7264 (``445eba9:rpp/objax.py`` l.12-41, = ``6279d5f:soft_emlp.py``),
    in place: each mixed linear layer draws a raw weight ``W0 = 0.9 * orthogonal`` and bias
    ``b0 = 0.9 * U(0, 1) / sqrt(out)``; its equivariant part is their projection, its free part ``0.1 W0``,
    ``0.1 b0`` (unprojected, so not equivariant: the free path starts at a tenth of the layer, not at
    1e-3 of an independent matrix); the nonlinearities are emlp's plain gated ones, without RPP's free
    swish path (which HEAD's ``RPPGatedNonlinearity`` added)."""
    import math

    import torch

    from rpp import nn as rnn

    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, rnn.RPPLinear):
                raw = torch.empty_like(m.weight_basic)
                torch.nn.init.orthogonal_(raw)
                raw.mul_(0.9)
                m.weight_coeff.copy_(m.weight_basis.project_flat(raw))
                m.weight_basic.copy_(0.1 * raw)
                if m.bias_coeff is not None:
                    b = torch.rand_like(m.bias_basic) * 0.9 / math.sqrt(m.out_features)
                    m.bias_coeff.copy_(m.bias_basis.project_flat(b))
                    m.bias_basic.copy_(0.1 * b)
    for block in model.modules():
        if isinstance(block, rnn.EMLPBlock) and isinstance(block.nonlinearity, rnn.RPPGatedNonlinearity):
            block.nonlinearity = rnn.GatedNonlinearity(block.nonlinearity.rep)
