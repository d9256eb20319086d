# Seconds on 2 CPU cores: the image pipeline on scikit-learn's digits at toy size.
name: digits_smoke
experiment: cifar10
seeds: 1
grid:
  model: [conv, mlp, rpp]
config:
  dataset: digits
  alpha: 1
  optimizer: adam
  lr: 0.003
  epochs: 2
  eval_every: 1
  checkpoint_every: 1
