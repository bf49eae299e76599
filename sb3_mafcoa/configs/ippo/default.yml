# Independent PPO: SB3's MLP on the agent's own observation.
n_timesteps: 1000000
n_envs: 8
policy_kwargs:
  net_arch: [64, 64]
