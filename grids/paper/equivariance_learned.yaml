# RPP paper section 5.3 (the original's experiments/Ensembles/modified_inertia.py and plotter.ipynb):
# does RPP learn less equivariance where the data are less symmetric? RPP-EMLP (ch 384, 3 layers) on
# inertia (exact O(3)) and modified inertia (O(2) left), 1000 train / 1000 test points, batch 500,
# Adam 3e-3, 50 epochs, 10 trials; the original's decays on the weights, basic 1.0 and equiv 1e-4,
# converted with prior_var_from_wd at 1000 examples (var = 1 / (2 * 1000 * wd): 5e-4 and 5.0).
# Every epoch logs the original's scale-adjusted equivariance error (one O(3) element per test point,
# + mean|g - I| in the denominator: equivariance_error_scaled) and rpp.nn.equivariance_error; the
# original reports the former at its epoch index 30 (after 31 epochs): inertia 0.073, modified 0.121.
#   python -m jobs.submit grids/paper/equivariance_learned.yaml
#   python -m analysis.report --table equivariance_learned
name: equivariance_learned
experiment: inertia
seeds: 10
grid:
  dataset: [inertia, modified_inertia]
config:
  model: rpp
  n_train: 1000
  n_test: 1000
  epochs: 50
  batch_size: 500
  lr: 0.003
  ch: 384
  num_layers: 3
  equiv_prior_var: 5.0
  basic_prior_var: 5.0e-4
  eval_every: 1
  checkpoint_every: 10
