"""Model choice by name, shared by the experiments: ``mlp``, ``emlp``, ``rpp``."""
from __future__ import annotations

from typing import Any

MODELS = ("mlp", "emlp", "rpp")


def build_model(name: str, rep_in: Any, rep_out: Any, group: Any, cfg: dict, hamiltonian: bool = False):
    """The network ``name`` with the experiment's width, depth and prior variances."""
    from rpp import nn as rnn

    common = dict(ch=cfg["ch"], num_layers=cfg["num_layers"])
    if name == "mlp":
        cls = rnn.MLPH if hamiltonian else rnn.MLP
        return cls(rep_in, rep_out, group, **common)
    if name == "emlp":
        cls = rnn.EMLPH if hamiltonian else rnn.EMLP
        return cls(rep_in, rep_out, group, **common)
    if name == "rpp":
        cls = rnn.RPPEMLPH if hamiltonian else rnn.RPPEMLP
        return cls(rep_in, rep_out, group, equiv_prior_var=cfg["equiv_prior_var"],
                   basic_prior_var=cfg["basic_prior_var"], **common)
    raise ValueError(f"unknown model {name!r}; choose one of {MODELS}")
