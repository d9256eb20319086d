# RPP paper Figure 2a, pendulum panels: the (windless) double spring pendulum with an exact model group,
# O(2) about z in R^3 (O2eR3), and a misspecified one, SO(3) (gravity leaves only the rotations about
# z). Expected: RPP close to EMLP where the group is exact, close to MLP (not worse) where it is wrong.
# The original's runners (experiments/perfect-symmetry, misspec-symmetry: pendulum_runner.py; see
# docs/original-code/synthetic.md section 4): 1000 full-batch Adam steps, 10 trials; RPP's weight decays
# as their plotters read them, converted with prior_var_from_wd at 500 examples (exact: basic 1.0,
# equiv 1e-4 -> 1e-3, 10; misspecified: 1e-5 both -> 100, 100); the misspecified runner's lr 2e-3.
# Our protocol otherwise (exact data, a test split, MLP and EMLP unregularised: the original decayed
# them too in these two runners).
name: symmetry_pendulum
experiment: windy_pendulum
seeds: 10
grid:
  group: [O2eR3, SO3]
  model: [mlp, emlp, rpp]
config:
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
