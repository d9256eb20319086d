"""Neural networks of the RPP paper: EMLP, RPP-EMLP, the MLP baseline, RPP convolutions.

>>> from rpp.nn import MLP, EMLP, RPPEMLP, EquivariantLinear, RPPLinear, BiLinear
>>> from rpp.nn import GatedNonlinearity, RPPConv, equivariance_error
"""

from .basis import HomBasis
from .bilinear import BiLinear
from .conv import ConvNet, RPPConv, RPPConvNet
from .diagnostics import (equivariance_error, free_fractions, layer_report, off_equivariant_fraction,
                          scale_adjusted_equivariance_error, zeroed)
from .emlp import EMLP, EMLPH, RPPEMLP, RPPEMLPH, EMLPBlock, hidden_reps
from .gated import GatedNonlinearity, RPPGatedNonlinearity, gate_indices, gated, swish
from .hamiltonian import hamiltonian_dynamics
from .linear import EquivariantLinear, RPPLinear, frozen_weights
from .mlp import MLP, MLPH, Swish
from .priors import (DEFAULT_BASIC_PRIOR_VAR, DEFAULT_EQUIV_PRIOR_VAR, PriorLayer, prior_penalty,
                     prior_var_from_wd, wd_from_prior_var)
from .stacked import stacked_forward

__all__ = [
    "HomBasis", "BiLinear", "ConvNet", "RPPConv", "RPPConvNet", "equivariance_error", "free_fractions", "layer_report",
    "scale_adjusted_equivariance_error",
    "off_equivariant_fraction", "EMLP", "EMLPH", "RPPEMLP", "RPPEMLPH", "EMLPBlock", "hidden_reps",
    "GatedNonlinearity", "RPPGatedNonlinearity", "gate_indices", "gated", "swish", "hamiltonian_dynamics",
    "EquivariantLinear", "RPPLinear", "frozen_weights", "MLP", "MLPH", "Swish", "DEFAULT_BASIC_PRIOR_VAR",
    "DEFAULT_EQUIV_PRIOR_VAR", "PriorLayer", "prior_penalty", "prior_var_from_wd", "wd_from_prior_var", "stacked_forward",
    "zeroed",
]
