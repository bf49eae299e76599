# The README main job (python -m sb3_mafcoa main): MAFC-OA on formation-3.
# Recipe of docs/experiments.md (E2/E4): frame-relative positions, 'best' rotation, shaped reward.
n_timesteps: 1000000
n_envs: 8
eval_freq: 50000
eval_episodes: 20
policy_kwargs:
  net_arch: {pi: [64], vf: [64]}
  features_extractor_kwargs:
    relative_positions: frame
    embed_dim: 64
    gat_heads: 4
    gat_head_dim: 16
    n_gat_layers: 3
    lstm_dim: 64
    action_lstm_dim: 32
