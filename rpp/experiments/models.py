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
        return cls(rep_in, rep_out, group, equiv_prior_var=cfg["equiv_prior_var"],
                   basic_prior_var=cfg["basic_prior_var"], bilinear_prior_var=cfg.get("bilinear_prior_var"),
                   **common, **bilinear)
    raise ValueError(f"unknown model {name!r}; choose one of {MODELS}")


def _xavier_(model) -> None:
    """objax's ``Linear`` initialisation (the original code's MLPs): xavier-normal weights, zero biases."""
    import torch

    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.Linear):
                torch.nn.init.xavier_normal_(m.weight)
                torch.nn.init.zeros_(m.bias)
