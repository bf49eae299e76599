# Agarwal et al. (2019) as in marl_transfer; their PPO settings (design doc §4), except the
# rollout size, kept equal to MAFC-OA's for an equal budget.
n_timesteps: 1000000
n_envs: 8
ppo:
  learning_rate: 1.0e-4
  n_epochs: 4
  batch_size: 96
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
