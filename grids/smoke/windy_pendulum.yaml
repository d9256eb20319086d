# A few minutes on 2 CPU cores: the windy pendulum grid at 100 epochs, 2 seeds (same data and models
# as grids/paper/windy_pendulum.yaml, which runs 2000 epochs and 10 seeds).
name: windy_pendulum_smoke
experiment: windy_pendulum
seeds: 2
grid:
  model: [mlp, emlp, rpp]
config:
  epochs: 100
  eval_every: 10
  checkpoint_every: 50
