# RPP paper Figure 2b, windy pendulum: RPP's test error over (equivariant x free) prior variances, as the
# original's prior-var-ablation/windy_runner.sh swept them: weight decays {1e-2, 1e-3, 1e-4, 1e-5, 1e-6}
# for each path, converted with prior_var_from_wd at 500 examples (var = 1 / (2 * 500 * wd)), under
# the protocol of that runner (protocol: original; its RPP decay also covered biases and bilinear
# weights). Its MLP and EMLP references are grids/paper/windy_pendulum_original.yaml. (The committed
# runner trained an MLP for every point of this sweep, docs/original-code/synthetic.md section 3; this
# grid trains the RPP the figure meant.) 25 points x 10 seeds, ~8 min per job on one core.
name: prior_var_windy_pendulum
experiment: windy_pendulum
seeds: 10
grid:
  equiv_prior_var: [0.1, 1.0, 10.0, 100.0, 1000.0]
  basic_prior_var: [0.1, 1.0, 10.0, 100.0, 1000.0]
config:
  model: rpp
  protocol: original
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
