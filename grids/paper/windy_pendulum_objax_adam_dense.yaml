# windy_pendulum_objax_adam.yaml with the equivariant layers' Adam moments on their dense weight entries
# (optimizer: objax_adam_dense, rpp.optim.ProjectedAdam): the original's objax EMLP held each layer's weight
# as a full matrix w used through its projection P w, so objax's Adam ran on the entries of w, where ours runs
# on the coefficients of an orthonormal basis. Where gradients sit far below sqrt(eps) = 1e-4 the two are
# the same (gradient descent); above it, Adam on the coefficients moves an orbit of k tied entries 1/sqrt(k)
# as far. The MLP has no equivariant layers (its runs are windy_pendulum_objax_adam's), hence EMLP and RPP.
name: windy_pendulum_objax_adam_dense
experiment: windy_pendulum
seeds: 10
grid:
  model: [emlp, rpp]
config:
  protocol: original
  optimizer: objax_adam_dense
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
