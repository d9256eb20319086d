# RPP paper, section 6.1: inertia (exact O(3) symmetry) and modified inertia (O(3) broken to O(2)),
# MLP vs EMLP vs RPP-EMLP, 10 trials each. Original code: 1000 train / 1000 test, bs 500, lr 3e-3,
# ch 384, 3 layers; anchors (10 trials, modified inertia, 500 epochs): MLP 4.79, EMLP 1.19, RPP < EMLP.
name: inertia
experiment: inertia
seeds: 10
grid:
  dataset: [inertia, modified_inertia]
  model: [mlp, emlp, rpp]
config:
  n_train: 1000
  n_test: 1000
  epochs: 500
  batch_size: 500
  lr: 0.003
  ch: 384
  num_layers: 3
  eval_every: 10
  checkpoint_every: 50
