# About a minute on 2 CPU cores: the MuJoCo SAC grid's three models on Hopper-v5 for 1,500 steps (500
# random, then 1,000 updates at batch 64), one seed, evaluated every 750 steps over 2 episodes. Checks the
# pipeline, not the returns.
name: mujoco_sac_smoke
experiment: mujoco_sac
seeds: 1
grid:
  model: [mlp, rpp_policy, rpp_policy_critic]
config:
  env: Hopper-v5
  total_steps: 1500
  start_steps: 500
  batch_size: 64
  eval_every: 750
  eval_episodes: 2
  log_every: 250
  checkpoint_every: 750
  publish_buffer: true
