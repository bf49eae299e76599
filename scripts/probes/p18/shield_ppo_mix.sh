#!/usr/bin/env bash
# P18f (twenty-third session): P18c's shielded PPO fine-tuning on the scenario's own obstacle mix (1-12 obstacles,
# the obstacles-6 default) instead of 12 obstacles only, for MAFC-OA (from the shipped E85) and for the original
# method (from the shipped E75, its equal-budget twin). P18c at 12 obstacles only gained nothing measurable at 12
# and lost 1-2 episodes at 1-6 obstacles.
# Usage: bash scripts/probes/p18/shield_ppo_mix.sh ALGO TIMESTEPS [SEED] [LR]   (ALGO: mafcoa|original;
# resumable: a second call with the same arguments goes on with train --resume)
set -e
cd "$(dirname "$0")/../../.."
ALGO=${1:?algo}; STEPS=${2:?timesteps}; SEED=${3:-8}; LR=${4:-1e-4}
case $ALGO in
  mafcoa|original) ;;
  *) echo "ALGO must be mafcoa or original, not $ALGO" >&2; exit 2 ;;
esac
ROOT=logs/exp_shieldppomix_lr${LR}_s$SEED; LOG=logs/probes/p18f_${ALGO}_lr${LR}_s$SEED.log
RUN=$ROOT/$ALGO/obstacles-6_1
mkdir -p logs/probes
extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
.venv/bin/python -m sb3_mafcoa train --algo $ALGO --scenario obstacles-6 --log-root $ROOT $extra --no-progress \
  --set seed=$SEED --set n_timesteps=$STEPS --set torch_threads=1 --set eval_freq=50000 --set eval_episodes=30 \
  --set init_from=sb3_mafcoa/checkpoints/${ALGO}_obstacles-6.zip \
  --set "policy_kwargs.safety_mask={}" --set ppo.learning_rate=$LR --set ppo.ent_coef=0.0 >> $LOG 2>&1
