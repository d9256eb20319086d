# The quickstart: MLP vs EMLP vs RPP-EMLP on the modified inertia task (O(3) broken to O(2) about z),
# two seeds each, small enough for a couple of minutes on 2 CPU cores.
name: quickstart
experiment: inertia
seeds: 2
grid:
  model: [mlp, emlp, rpp]
config:
  dataset: modified_inertia
  n_train: 1000
  epochs: 250
  ch: 128
  eval_every: 10
  checkpoint_every: 50
