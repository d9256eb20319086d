# The windy pendulum under the original code's protocol (windy_pendulum_original.yaml) trained with the
# optimiser that code used, objax's Adam (rpp.optim.ObjaxAdam: eps 1e-8 added *inside* the square root,
# so parameters whose gradients fall below ~1e-4 take gradient-descent steps instead of Adam's lr-sized
# ones). Everything else as windy_pendulum_original.yaml; anchors (10 trials, val split): MLP 9.36e-4,
# EMLP 5.71e-4, RPP 3.61e-4. See docs/original-code/synthetic.md section 7.
name: windy_pendulum_objax_adam
experiment: windy_pendulum
seeds: 10
grid:
  model: [mlp, emlp, rpp]
config:
  protocol: original
  optimizer: objax_adam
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
