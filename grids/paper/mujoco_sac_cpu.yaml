# The MuJoCo SAC grid sized for a 2-core CPU machine: Hopper-v5, the three models, 4 seeds, 100k steps
# (the paper protocol otherwise: see mujoco_sac.yaml). Measured here with two 1-thread worker slots:
# see the README for the seconds per job of each model. Submit the seeds in the order to finish them:
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml seeds=[0,1] priority=-1
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml seeds=[2,3] priority=-2
# Another env, as run here for HalfCheetah-v5 (seeds 0-2; the rest of the grid as it is):
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml config.env=HalfCheetah-v5 'seeds=[0,1,2]'
# The baseline on another env, for its replay buffer (mujoco_transition_cpu.yaml needs it), as run here:
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml 'grid.model=[mlp]' 'seeds=[0]' config.env=Swimmer-v5
# Swimmer-v5 and Ant-v5, every model at seed 0, as run here (Ant's untrained policy stands still for the whole
# episode, so 100k steps are too few for it: see the README):
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml config.env=Swimmer-v5 'seeds=[0]'
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml config.env=Ant-v5 'seeds=[0]'
# then Swimmer's seed 1 and Humanoid-v5 (no RPP critic, as in the paper), 18-37 and 24-35 minutes a job here:
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml config.env=Swimmer-v5 'seeds=[1]'
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml config.env=Humanoid-v5 'grid.model=[mlp,rpp_policy]' 'seeds=[0]'
# (those two ran before the override below: their MLPs saw the RPP networks' 45-entry state, and the README
# lists them apart; the same command now gives the original's 270-entry MLP inputs, run in a later session:
# 42 and 51 minutes of training beside another run), then Swimmer's seeds 2-3 of the MLP (24 minutes a job):
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml config.env=Swimmer-v5 'seeds=[2,3]' 'grid.model=[mlp]'
# Hopper's RPP policy with the original's Adam (moments on dense entries), and with its initialisation too
# (32-36 and 31 minutes a job beside another run; analysis.rl lists them as models of their own):
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml 'grid.model=[rpp_policy]' config.equiv_adam=dense
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml 'grid.model=[rpp_policy]' config.equiv_adam=dense config.rpp_init=original 'seeds=[0]'
# Walker2d-v5's RPP policy with a free-path prior that matters (decay 100 = prior variance 0.005 on every free
# weight and bias of the actor, against the paper's 1e-6 = 5e5; analysis.rl lists it as its own model):
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml 'grid.model=[rpp_policy]' config.env=Walker2d-v5 config.actor_basic_wd=100.0 'seeds=[0,1]'
# and the exactly equivariant policy (emlp_policy: the RPP actor without its free path; not in the paper):
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml 'grid.model=[emlp_policy]' config.env=Walker2d-v5 'seeds=[0,1,2]'
# and the RPP policy + critic without free paths (emlp_policy_critic: an EMLP actor and invariant EMLP critics):
#   python -m jobs.submit grids/paper/mujoco_sac_cpu.yaml 'grid.model=[emlp_policy_critic]' config.env=Walker2d-v5 'seeds=[0,1,2,3]'
name: mujoco_sac_cpu
experiment: mujoco_sac
seeds: 4
grid:
  model: [mlp, rpp_policy, rpp_policy_critic]
config:
  env: Hopper-v5
  variant: verified
  total_steps: 100000
  eval_every: 10000
  checkpoint_every: 10000
overrides:
  # Humanoid's MLPs see what the original's saw: cinert, cvel and qfrc_actuator as well (270 entries, not 45)
  - match: {env: Humanoid-v5}
    set: {mlp_inputs: original}
max_attempts: 3
