# Seconds on 2 CPU cores: grids/paper/uci_prior_sweep.yaml at toy size (2 x 2 weight decays).
name: uci_prior_sweep_smoke
experiment: uci
seeds: 1
grid:
  conv_wd: [1.0e-4, 1.0]
  basic_wd: [1.0e-4, 1.0]
config:
  dataset: diabetes
  model: rpp
  standardize: none
  epochs: 3
  ch: 8
  num_layers: 2
  eval_every: 1
  checkpoint_every: 1
