# RPP paper Figure 2b, modified inertia: RPP's test error over (equivariant x free) prior variances. The
# original's runner changed over its history (experiments/prior-var-ablation/inertia_runner.sh: 51ffe4d
# swept weight decays 1e-2..1e-6 on both paths, 6279d5f 1e-1..0, 4018c0c (the last) basic 5e-2, 5e-1 with
# 1e-3..100 commented out), and its plotter (modified_inertia_plotter.ipynb at HEAD, the paper's panel)
# reads basic decays {1e-1, 1, 10, 100} x equivariant decays {1e-2, ..., 1e-5}, beside MLP 4.79 and EMLP
# 1.05. This grid covers all of it: basic decays 1e-6..100, equivariant 1e-6..1e-2 (on the weights only,
# as modified_inertia.py), converted with prior_var_from_wd at 1000 examples (var = 1 / (2 * 1000 * wd));
# 500 epochs, ch 384, 10 trials per cell as modified_inertia.py. MLP and EMLP references:
# grids/paper/inertia.yaml. grids/paper/inertia_prior_ablation.yaml is the one-dimensional version.
name: prior_var_modified_inertia
experiment: inertia
seeds: 10
grid:
  equiv_prior_var: [0.05, 0.5, 5.0, 50.0, 500.0]
  basic_prior_var: [0.000005, 0.00005, 0.0005, 0.005, 0.05, 0.5, 5.0, 50.0, 500.0]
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
