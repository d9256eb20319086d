# Why RPP is not close to EMLP on the exact-symmetry pendulum (grid symmetry_pendulum): a test of one
# explanation. The original's pendulum runners (experiments/perfect-symmetry and misspec-symmetry,
# pendulum_runner.py l.74-76) add equiv_wd * |theta|^2 for every parameter not named *_basic, for every
# model, and their plotters read the MLP and EMLP files log_{mlp,emlp}_basic0.01_equiv0.0001.pkl: every MLP
# and EMLP weight and bias decayed by 1e-4, prior variance 1 / (2 * 500 * 1e-4) = 10
# (docs/original-code/synthetic.md section 4). symmetry_pendulum leaves them unregularised; this grid is the
# same protocol with that prior on every MLP / EMLP parameter (RPP is symmetry_pendulum's, unchanged).
name: symmetry_pendulum_decayed_baselines
experiment: windy_pendulum
seeds: 10
grid:
  group: [O2eR3, SO3]
  model: [mlp, emlp]
config:
  baseline_prior_var: 10.0
  wind_scale: 0.0
  n_train: 500
  n_test: 500
  epochs: 1000
  batch_size: 500
  lr: 0.003
  ch: 128
  num_layers: 3
  equiv_prior_var: 10.0
  basic_prior_var: 0.001
  eval_every: 20
  checkpoint_every: 50
overrides:
  - match: {group: SO3}
    set: {lr: 0.002}
