# RPP paper C.4: transition models x_{t+1} = x_t + NN(x_t, u_t) on the replay buffers of the MuJoCo SAC
# grid's baseline runs (grids/paper/mujoco_sac.yaml: each job waits for the mlp SAC job of its env and
# seed, and reads the replay_buffer artefact it published). MLP (2 x 256, swish) vs RPP-EMLP on the
# env's reps, both variants (verified: checked in the simulator; paper: the original's). 5,000 chunks
# of 10 transitions, 50 held-out trajectories of 100 steps, l1 rollout loss, 500 epochs, Adam 1e-3,
# batch 500, priors 1e6 / 3 (the paper's).
name: mujoco_transition
experiment: mujoco_transition
seeds: 4
grid:
  env: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Swimmer-v5, Ant-v5, Humanoid-v5]
  model: [mlp, rpp]
  variant: [verified, paper]
exclude:
  - {model: mlp, variant: paper}    # the MLP has no reps
needs:
  replay_buffer: {grid: mujoco_sac, match: [env, seed], where: {model: mlp}}
