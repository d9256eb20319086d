# Seconds on 2 CPU cores: the transition models on the smoke SAC grid's 1,500-step buffer
# (grids/smoke/mujoco_sac.yaml, which publishes it), at toy size. Checks the pipeline, not the models.
name: mujoco_transition_smoke
experiment: mujoco_transition
seeds: 1
grid:
  model: [mlp, rpp]
config:
  env: Hopper-v5
  n_chunks: 100
  chunk_len: 5
  n_heldout: 2
  heldout_len: 10
  horizons: [1, 5, 10]
  ch: 32
  epochs: 3
  eval_every: 1
  checkpoint_every: 1
  batch_size: 50
needs:
  replay_buffer: {grid: mujoco_sac_smoke, match: [env, seed], where: {model: mlp}}
