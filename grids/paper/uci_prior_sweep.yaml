# RPP's two priors on UCI data (paper 5.4: the conv path's prior should matter little where the
# translation prior is wrong): the weight decays of the conv and the fully connected paths swept over the
# values of the original's experiments/UCI/conv_wd_sweep.sh ({1e-6, 1e-4, 1e-2, 1}; that script loops over
# an unused variable and passes an empty --conv_wd, so it never ran this sweep as written), both paths
# swept here. Diabetes (bundled), z-scored, 1000 epochs; conv and MLP references come from
# grids/paper/uci_diabetes.yaml (same data set and standardisation). analysis.images_uci draws the heat map.
name: uci_prior_sweep
experiment: uci
seeds: 2
grid:
  conv_wd: [1.0e-6, 1.0e-4, 1.0e-2, 1.0]
  basic_wd: [1.0e-6, 1.0e-4, 1.0e-2, 1.0]
config:
  dataset: diabetes
  model: rpp
  standardize: zscore
  epochs: 1000
