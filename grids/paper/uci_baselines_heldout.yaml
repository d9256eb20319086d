# The baselines of grids/paper/uci_prior_sweep_heldout.yaml given a decay and tuned the same way
# (baseline_decay: true; the original's conv and MLP had none): conv with conv_wd on its convolutions,
# the MLP with basic_wd on its fully connected layers, over the sweep's values, on diabetes's raw target
# with the same 53 held-out training rows. Per seed and model the decay with the lowest final val_rmse
# is chosen (python -m analysis.report --table uci_selected); the test rows play no part.
name: uci_baselines_heldout
experiment: uci
seeds: 5
grid:
  model: [conv, mlp]
  conv_wd: [1.0e-4, 1.0e-2, 1.0, 100.0]
  basic_wd: [1.0e-2, 1.0, 100.0, 1.0e+4]
config:
  dataset: diabetes
  standardize: none
  val_fraction: 0.15
  baseline_decay: true
  epochs: 1000
exclude:  # each model has one path: its other decay stays at the first value
  - {model: conv, basic_wd: 1.0}
  - {model: conv, basic_wd: 100.0}
  - {model: conv, basic_wd: 1.0e+4}
  - {model: mlp, conv_wd: 1.0e-2}
  - {model: mlp, conv_wd: 1.0}
  - {model: mlp, conv_wd: 100.0}
