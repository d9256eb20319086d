# Seconds on 2 CPU cores: the UCI pipeline on scikit-learn's diabetes at toy size.
name: uci_smoke
experiment: uci
seeds: 1
grid:
  model: [conv, mlp, rpp]
config:
  dataset: diabetes
  epochs: 3
  ch: 8
  num_layers: 2
  eval_every: 1
  checkpoint_every: 1
