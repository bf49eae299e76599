#!/usr/bin/env bash
# P18c (twenty-first session): PPO fine-tuning of the shipped 6-agent E85 with the safety mask in its policy
# (shielded RL: the mask acts in PPO's rollouts and in its update), at 12 obstacles, a small step size and no
# entropy bonus. PPO after a warm start lost what the warm start taught in every earlier try (E26 and others);
# the question is whether it does under the mask too, where its exploration cannot walk into an obstacle.
# Usage: bash scripts/probes/p18/shield_ppo.sh TIMESTEPS [SEED] [LR]   (resumable with train --resume)
set -e
cd "$(dirname "$0")/../../.."
STEPS=${1:?timesteps}; SEED=${2:-8}; LR=${3:-3e-5}
ROOT=logs/exp_shieldppo_lr${LR}_s$SEED; LOG=logs/probes/p18_shieldppo_lr${LR}_s$SEED.log
RUN=$ROOT/mafcoa/obstacles-6_1
mkdir -p logs/probes
extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
.venv/bin/python -m sb3_mafcoa train --algo mafcoa --scenario obstacles-6 --log-root $ROOT $extra --no-progress \
  --set seed=$SEED --set n_timesteps=$STEPS --set torch_threads=1 --set eval_freq=25000 --set eval_episodes=30 \
  --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --set "env_kwargs={n_obstacles: 12}" \
  --set "policy_kwargs.safety_mask={}" --set ppo.learning_rate=$LR --set ppo.ent_coef=0.0 >> $LOG 2>&1
