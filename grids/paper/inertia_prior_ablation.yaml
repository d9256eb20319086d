# RPP paper's prior-variance ablation on modified inertia: how tight the free path's prior must be.
# The original runners' default basic_wd=1e2 at 1000 examples is basic_prior_var = 1/(2*1000*1e2) = 5e-6.
name: inertia_prior_ablation
experiment: inertia
seeds: 2
priority: 10
grid:
  basic_prior_var: [0.00001, 0.0001, 0.001, 0.01, 0.1, 1.0]
config:
  dataset: modified_inertia
  model: rpp
  n_train: 1000
  epochs: 500
  ch: 384
  eval_every: 10
