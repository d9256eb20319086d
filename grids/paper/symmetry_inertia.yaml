# RPP paper Figure 2a, inertia panels: the (unmodified) inertia task with an exact model group, O(3),
# and a misspecified one, SL(3) (larger than O(3): volume-preserving shears are not symmetries of the
# inertia matrix). Expected: RPP close to EMLP with O(3), close to MLP (not worse) with SL(3).
# The original's runners (perfect-symmetry, misspec-symmetry: inertia_runner.py): 1000 train / 1000
# test points, bs 500, 300 epochs, Adam 3e-3, ch 384, 3 layers, 10 trials; RPP's weight decays as their
# plotters read them, converted with prior_var_from_wd at 1000 examples (exact: basic 100, equiv 1e-3
# -> 5e-6, 0.5; misspecified: 1e-5 both -> 50, 50). MLP and EMLP unregularised, as there. The
# equivariance error of SL(3) models is measured under SO(3).
name: symmetry_inertia
experiment: inertia
seeds: 10
grid:
  group: [O3, SL3]
  model: [mlp, emlp, rpp]
config:
  dataset: inertia
  n_train: 1000
  n_test: 1000
  epochs: 300
  batch_size: 500
  lr: 0.003
  ch: 384
  num_layers: 3
  equiv_prior_var: 0.5
  basic_prior_var: 5.0e-6
  eval_every: 10
  checkpoint_every: 50
overrides:
  - match: {group: SL3, model: rpp}
    set: {equiv_prior_var: 50.0, basic_prior_var: 50.0}
