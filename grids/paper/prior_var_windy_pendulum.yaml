# RPP paper Figure 2b, windy pendulum: RPP's test error over (equivariant x free) prior variances, in the
# region of the original's last real-RPP sweep (experiments/prior-var-ablation at 4018c0c: windy_runner.sh
# and windy_pendulum_plotter.ipynb, which reads log_basic* files): weight decays basic {1e-3, ..., 100} x
# equivariant {1e-2, ..., 1e-5}, converted with prior_var_from_wd at 500 examples (var = 1 / (2 * 500 *
# wd)), under that runner's protocol (protocol: original; its RPP decay also covered biases and bilinear
# weights). Earlier runners swept 1e-2..1e-6 on both paths (51ffe4d); the later one (5233822) trained an
# MLP at every point (docs/original-code/synthetic.md section 3). Its MLP and EMLP references are
# grids/paper/windy_pendulum_original.yaml. 24 points x 10 seeds, ~8-15 min per job on one core.
name: prior_var_windy_pendulum
experiment: windy_pendulum
seeds: 10
grid:
  equiv_prior_var: [0.1, 1.0, 10.0, 100.0]
  basic_prior_var: [0.00001, 0.0001, 0.001, 0.01, 0.1, 1.0]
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
