#!/usr/bin/env bash
# P14 prerequisite: E93's command (13th session) with 3 rounds, rerun at HEAD; resumable with --resume
cd "$(dirname "$0")/../../.."
mkdir -p logs/probes
extra=""
[ -d logs/exp_bigrounds_s8/mafcoa/obstacles-3_1 ] && extra="--resume"
.venv/bin/python -m sb3_mafcoa train --algo mafcoa --scenario obstacles-3 --log-root logs/exp_bigrounds_s8 $extra --set seed=8 --set n_timesteps=0 \
  --set torch_threads=1 --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-3.zip \
  --set "env_kwargs={n_obstacles: 12}" \
  --set "imitation={expert: planner, expert_kwargs: {agent_margin: 0.14}, soft_labels: 0.05, regret_weight: 10, iterations: 3, steps_per_iteration: 3000, epochs: 10, batch_size: 256, augment_symmetries: true}"
