# RPP on the windy pendulum as the paper's table most likely ran it: windy_pendulum_objax_adam.yaml (the
# original protocol and objax's Adam) with RPP initialised as the original's MixedEMLP was before commit
# 24f7264 (rpp_init: early; 445eba9:rpp/objax.py: the free path starts at a tenth of the layer's raw,
# unprojected 0.9-scaled orthogonal weight and bias, the gated nonlinearities are emlp's plain ones). The
# table's RPP file was written by the b639348 runner, run by 05-06, before that change
# (docs/original-code/synthetic.md section 2). Anchor (10 trials, val split): RPP 3.61e-4.
name: windy_pendulum_objax_adam_early_rpp
experiment: windy_pendulum
seeds: 10
grid:
  model: [rpp]
config:
  protocol: original
  optimizer: objax_adam
  rpp_init: early
  wind_scale: 0.01
  n_train: 500
  n_test: 500
  epochs: 1000
  batch_size: 500
  lr: 0.003
  ch: 128
  num_layers: 3
  equiv_prior_var: 100.0
  basic_prior_var: 10.0
  eval_every: 20
  checkpoint_every: 50
