# MAFC-OA defaults for every scenario without its own file (see docs/experiments.md).
# relative_positions "frame": team positions relative to the receiver before MLP1; it learned
# formation-3 where "edge" (team-batched) did not within 600k agent-steps.
n_timesteps: 1000000
n_envs: 8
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
