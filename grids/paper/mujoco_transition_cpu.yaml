# The transition models on the CPU-sized SAC grid's buffers (grids/paper/mujoco_sac_cpu.yaml: Hopper-v5,
# 100k steps, 4 seeds); otherwise the paper protocol of mujoco_transition.yaml.
name: mujoco_transition_cpu
experiment: mujoco_transition
seeds: 4
grid:
  env: [Hopper-v5]
  model: [mlp, rpp]
  variant: [verified, paper]
exclude:
  - {model: mlp, variant: paper}
needs:
  replay_buffer: {grid: mujoco_sac_cpu, match: [env, seed], where: {model: mlp}}
