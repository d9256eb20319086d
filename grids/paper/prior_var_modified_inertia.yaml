# RPP paper Figure 2b, modified inertia: RPP's test error over (equivariant x free) prior variances, as
# the original's prior-var-ablation/inertia_runner.sh swept them: weight decays {1e-2, ..., 1e-6} for
# each path (on the weights only, as modified_inertia.py), converted with prior_var_from_wd at 1000
# examples (var = 1 / (2 * 1000 * wd)); 500 epochs, ch 384. MLP and EMLP references: grids/paper/inertia.yaml.
# grids/paper/inertia_prior_ablation.yaml is the one-dimensional version (free path only).
name: prior_var_modified_inertia
experiment: inertia
seeds: 10
grid:
  equiv_prior_var: [0.05, 0.5, 5.0, 50.0, 500.0]
  basic_prior_var: [0.05, 0.5, 5.0, 50.0, 500.0]
config:
  dataset: modified_inertia
  model: rpp
  n_train: 1000
  n_test: 1000
  epochs: 500
  batch_size: 500
  ch: 384
  eval_every: 10
  checkpoint_every: 50
