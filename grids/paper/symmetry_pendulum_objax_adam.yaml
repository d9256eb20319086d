# RPP paper Figure 2a, pendulum panels, under the original runners' protocol as far as we know it: the
# pooled rtol-1e-4 data scored on the val split (protocol: original), objax's Adam (eps inside the square
# root, rpp.optim.ObjaxAdam: the optimiser the original trained every objax experiment with), and the
# runners' weight decay on every parameter not named *_basic for *every* model (pendulum_runner.py
# l.74-76: MLP and EMLP decayed by equiv_wd 1e-4 = prior variance 10 at 500 examples; RPP's decays as its
# plotters read them). Otherwise symmetry_pendulum.yaml and symmetry_pendulum_decayed_baselines.yaml;
# see docs/original-code/synthetic.md sections 4 and 7.
name: symmetry_pendulum_objax_adam
experiment: windy_pendulum
seeds: 10
grid:
  group: [O2eR3, SO3]
  model: [mlp, emlp, rpp]
config:
  protocol: original
  optimizer: objax_adam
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
  - match: {group: SO3, model: rpp}
    set: {equiv_prior_var: 100.0, basic_prior_var: 100.0}
