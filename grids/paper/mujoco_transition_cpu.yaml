# The transition models on the CPU-sized SAC grid's buffers (grids/paper/mujoco_sac_cpu.yaml, 100k steps;
# its baseline jobs publish the buffers), sized for a 2-core CPU: 200 epochs instead of the paper's 500
# (measured here: ~1 s per epoch for the MLP, ~3 s for the RPP, with 4 busy processes on 2 cores).
# The paper variant only where its reps differ from the verified ones (Swimmer's; Hopper's,
# HalfCheetah's and Walker2d's are the same). Submit each env with the seeds whose SAC job exists, e.g.
#   python -m jobs.submit grids/paper/mujoco_transition_cpu.yaml 'grid.env=[Hopper-v5]' 'seeds=[0,1]'
# Humanoid-v5 (not in the list below; its paper reps differ from the verified ones, so all three models run):
#   python -m jobs.submit grids/paper/mujoco_transition_cpu.yaml 'grid.env=[Humanoid-v5]' 'seeds=[0]'
# (on the buffer of Humanoid's first seed-0 MLP, whose MLPs saw the 45-entry state; the seed has a second MLP job
# now, with the original's 270-entry inputs, so a new Humanoid seed-0 submission must pick one, e.g. with
# 'needs.replay_buffer.where.mlp_inputs=original'; the transition models see the same 50 features either way)
name: mujoco_transition_cpu
experiment: mujoco_transition
seeds: 2
grid:
  env: [Hopper-v5, HalfCheetah-v5, Swimmer-v5, Walker2d-v5]
  model: [mlp, rpp]
  variant: [verified, paper]
config:
  epochs: 200
  eval_every: 20
  checkpoint_every: 20
overrides:
  # its first run blew up inside a training rollout (states 1e22 at epoch 36, loss NaN, 3 attempts):
  # the training rollouts clamp states to 10x the largest training |feature| (a no-op for the others)
  - match: {env: Swimmer-v5, model: rpp, variant: verified}
    set: {clip_states: 10.0}
  # the same on HalfCheetah, whose seed-0 RPP run went NaN at step 37 on each of its 3 attempts
  - match: {env: HalfCheetah-v5, model: rpp}
    set: {clip_states: 10.0}
exclude:
  - {model: mlp, variant: paper}
  - {env: Hopper-v5, variant: paper}
  - {env: HalfCheetah-v5, variant: paper}
  - {env: Walker2d-v5, variant: paper}
needs:
  replay_buffer: {grid: mujoco_sac_cpu, match: [env, seed], where: {model: mlp}}
