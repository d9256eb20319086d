# The UCI pipeline on the one regression set available offline (scikit-learn's diabetes, 442 x 10 on a
# 4x4 grid), at the paper protocol otherwise (grids/paper/uci.yaml), 1000 epochs, 5 seeds.
name: uci_diabetes
experiment: uci
seeds: 5
grid:
  model: [conv, mlp, rpp]
config:
  dataset: diabetes
  epochs: 1000
