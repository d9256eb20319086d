# The UCI pipeline on the one regression set available offline (scikit-learn's diabetes, 442 x 10 on a
# 4x4 grid), at the paper protocol otherwise (grids/paper/uci.yaml), 1000 epochs, 5 seeds; with the
# original's raw target (standardize: none) and with features and target z-scored by the training set.
name: uci_diabetes
experiment: uci
seeds: 5
grid:
  standardize: [none, zscore]
  model: [conv, mlp, rpp]
config:
  dataset: diabetes
  epochs: 1000
