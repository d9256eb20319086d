# (Ruled out; the explanation found later is the optimiser: grids/paper/windy_pendulum_objax_adam.yaml.)
# Why the paper's windy-pendulum MLP (9.36e-4) is six times worse than the same MLP under the original's
# protocol here (1.6e-4): a test of one explanation. The table's MLP file, mlplog_basic0.0001_equiv0.0001.pkl,
# was written by a runner with --network (the output prefix), i.e. the version of 4018c0c, and is older
# than its EMLP file (docs/original-code/synthetic.md section 1). Until that commit the runner's loss added
# equiv_wd * |theta|^2 for every parameter *not named *_basic*; 4018c0c changed both at once (the --network
# dispatch and the decay to names ending in w_equiv), so a run between them decayed every weight and bias of
# the MLP (and of the EMLP, whose 05-20 value was 6.6e-4, re-run later at 5.71e-4) by the default equiv_wd
# 1e-4: prior variance 1 / (2 * 500 * 1e-4) = 10. This grid is the original's protocol with that prior on
# every MLP / EMLP parameter; grids/paper/windy_pendulum_original.yaml is the same without it.
name: windy_pendulum_decayed_baselines
experiment: windy_pendulum
seeds: 10
grid:
  model: [mlp, emlp]
config:
  protocol: original
  baseline_prior_var: 10.0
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
