# RPP paper, appendix C.3 / Table 4 / Figure 6: SAC on six MuJoCo envs, MLP vs RPP-EMLP policy vs RPP-EMLP
# policy and critics, 4 seeds, 1M steps (68 jobs: Humanoid with an RPP critic is excluded, as in the paper,
# which could not train it). A GPU-cluster grid: see the README for the measured seconds per 1M steps.
# The original code's protocol (RL/train_rpp.py): lr 3e-4, batch 256, (256, 256), gamma 0.99, 10k random
# steps, one update per step, target entropy -|A|/2, clip 0.5, eval every 10k steps over 10 episodes.
name: mujoco_sac
experiment: mujoco_sac
seeds: 4
grid:
  env: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Swimmer-v5, Ant-v5, Humanoid-v5]
  model: [mlp, rpp_policy, rpp_policy_critic]
config:
  variant: verified
  total_steps: 1000000
  checkpoint_every: 50000
  mlp_inputs: original          # the MLPs see what the original's did (differs on Humanoid only: 270 entries)
overrides:                      # Table 4's critic tau for the RPP models (baseline .005 everywhere)
  - match: {env: Walker2d-v5, model: rpp_policy}
    set: {tau: 0.004}
  - match: {env: Walker2d-v5, model: rpp_policy_critic}
    set: {tau: 0.004}
  - match: {env: Swimmer-v5, model: rpp_policy}
    set: {tau: 0.004}
  - match: {env: Swimmer-v5, model: rpp_policy_critic}
    set: {tau: 0.004}
exclude:
  - {env: Humanoid-v5, model: rpp_policy_critic}
max_attempts: 3
