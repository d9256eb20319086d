# How equivariant SAC's policies become (eval_equiv_err, logged at every evaluation: the mean action's
# relative equivariance error on the evaluation states, rpp.rl.networks.policy_equivariance_error), for the
# MLP and the RPP policy on a soft symmetry (Hopper-v5's mirror) and an exact one (Walker2d-v5's leg swap):
# the mujoco_sac_cpu protocol stopped at 30k steps (20k updates), so that it fits beside a longer grid.
# Kept apart from mujoco_sac_cpu, whose tables compare 100k-step runs. As run here (seed 0, one job a core):
#   python -m jobs.submit grids/paper/mujoco_sac_equivariance.yaml 'seeds=[0]'
# and the RPP policy with a free-path prior that matters (decay 100 on the actor's free path, prior variance 0.005):
#   python -m jobs.submit grids/paper/mujoco_sac_equivariance.yaml 'grid.model=[rpp_policy]' config.actor_basic_wd=100.0
# How invariant the critics become (eval_critic_equiv_err, which older runs did not log): Walker2d's RPP policy + critic at
# seeds 0-1 and its MLP at seeds 2-3 (seeds 0-1 had run before the metric existed):
#   python -m jobs.submit grids/paper/mujoco_sac_equivariance.yaml 'grid.model=[rpp_policy_critic]' 'grid.env=[Walker2d-v5]'
#   python -m jobs.submit grids/paper/mujoco_sac_equivariance.yaml 'grid.model=[mlp]' 'grid.env=[Walker2d-v5]' 'seeds=[2,3]'
name: mujoco_sac_equivariance
experiment: mujoco_sac
seeds: 2
grid:
  env: [Hopper-v5, Walker2d-v5]
  model: [mlp, rpp_policy]
config:
  variant: verified
  total_steps: 30000
  eval_every: 10000
  checkpoint_every: 10000
  publish_buffer: false
max_attempts: 3
