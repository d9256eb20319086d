# The windy pendulum under the protocol of the original code's table (docs/original-code/synthetic.md):
# one pool of 5000 chunks integrated at rtol 1e-4 in float32, a random 500 / 500 / 500 split of it per
# trial, 1000 full-batch Adam steps, the *val* split reported (the one RPP's weight decays were chosen
# on), emlp's full bilinear layers, objax-initialised MLPs, MLP and EMLP unregularised, and RPP with
# basic_wd 1e-4 and equiv_wd 1e-5 on every other parameter (bilinear weights included), i.e. prior
# variances 1 / (2 * 500 * wd) = 10 and 100. Anchors (10 trials, val split): MLP 9.36e-4, EMLP
# 5.71e-4, RPP 3.61e-4. grids/paper/windy_pendulum.yaml is the same comparison under our protocol.
# Trained with torch's Adam; the original trained with objax's: windy_pendulum_objax_adam.yaml.
name: windy_pendulum_original
experiment: windy_pendulum
seeds: 10
grid:
  model: [mlp, emlp, rpp]
config:
  protocol: original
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
