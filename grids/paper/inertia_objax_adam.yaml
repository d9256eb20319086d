# inertia.yaml trained with objax's Adam (optimizer: objax_adam, rpp.optim.ObjaxAdam: eps 1e-8 inside the
# square root), the optimiser the original code trained every objax experiment with. Does the paper's
# inertia / modified-inertia comparison change under it? (On the windy pendulum only the MLP was slowed,
# see windy_pendulum_objax_adam.yaml.) Everything else as inertia.yaml.
name: inertia_objax_adam
experiment: inertia
seeds: 10
grid:
  dataset: [inertia, modified_inertia]
  model: [mlp, emlp, rpp]
config:
  optimizer: objax_adam
  n_train: 1000
  n_test: 1000
  epochs: 500
  batch_size: 500
  lr: 0.003
  ch: 384
  num_layers: 3
  eval_every: 10
  checkpoint_every: 50
