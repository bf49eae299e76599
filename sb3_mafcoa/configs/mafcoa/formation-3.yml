# The README main job (python -m sb3_mafcoa main): MAFC-OA on formation-3.
# Recipe of docs/experiments.md E16: a DAgger warm start from the classical controller (3 rounds,
# 72k agent-steps), then 300k agent-steps of PPO at lr 1e-4. Frame-relative positions, 'best'
# rotation, shaped reward. The PPO-only recipe (E2/E4, 0.88-0.94 after 1M agent-steps) is
#   python -m sb3_mafcoa train --scenario formation-3 --config sb3_mafcoa/configs/mafcoa/default.yml
n_timesteps: 300000
n_envs: 8
eval_freq: 50000
eval_episodes: 20
imitation:
  iterations: 3
  steps_per_iteration: 1000
  epochs: 10
  batch_size: 256
ppo:
  learning_rate: 0.0001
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
