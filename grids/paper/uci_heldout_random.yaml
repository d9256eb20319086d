# grids/paper/uci_prior_sweep_heldout.yaml and uci_baselines_heldout.yaml in one grid, with the 53
# held-out rows a seeded random choice of the 353 training rows (val_rows: random) instead of the last
# 53 in file order: does the choice of decays, and so the comparison, depend on which rows are held out?
# Per seed and model the decays with the lowest final val_rmse are chosen (python -m analysis.report
# --table uci_selected_random); the test rows (the last 20%) play no part.
name: uci_heldout_random
experiment: uci
seeds: 5
grid:
  model: [conv, mlp, rpp]
  conv_wd: [1.0e-4, 1.0e-2, 1.0, 100.0]
  basic_wd: [1.0e-2, 1.0, 100.0, 1.0e+4]
config:
  dataset: diabetes
  standardize: none
  val_fraction: 0.15
  val_rows: random
  baseline_decay: true
  epochs: 1000
exclude:  # the conv model and the MLP have one path each: their other decay stays at the first value
  - {model: conv, basic_wd: 1.0}
  - {model: conv, basic_wd: 100.0}
  - {model: conv, basic_wd: 1.0e+4}
  - {model: mlp, conv_wd: 1.0e-2}
  - {model: mlp, conv_wd: 1.0}
  - {model: mlp, conv_wd: 100.0}
