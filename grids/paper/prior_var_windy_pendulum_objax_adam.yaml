# RPP paper Figure 2b, windy pendulum, with the original's optimiser: prior_var_windy_pendulum.yaml (the
# region of the original's last real-RPP sweep, converted at 500 examples, under protocol: original)
# trained with objax's Adam (optimizer: objax_adam, rpp.optim.ObjaxAdam), as the original runner was.
# Its MLP and EMLP references are grids/paper/windy_pendulum_objax_adam.yaml. 24 points x 10 seeds,
# ~5 min per job on one core of a Zen 5.
name: prior_var_windy_pendulum_objax_adam
experiment: windy_pendulum
seeds: 10
grid:
  equiv_prior_var: [0.1, 1.0, 10.0, 100.0]
  basic_prior_var: [0.00001, 0.0001, 0.001, 0.01, 0.1, 1.0]
config:
  model: rpp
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
  eval_every: 50
  checkpoint_every: 50
