#!/usr/bin/env bash
# P18f (twenty-third session): P18c's shielded PPO fine-tuning on the scenario's own obstacle mix (1-12 obstacles,
# the obstacles-6 default) instead of 12 obstacles only, for MAFC-OA (from the shipped E85) and for the original
# method (from the shipped E75, its equal-budget twin). P18c at 12 obstacles only gained nothing measurable at 12
# and lost 1-2 episodes at 1-6 obstacles.
# P18g (twenty-fourth session): COEF > 0 adds policy_kwargs.mask_loss_coef=COEF, a loss term that teaches the
# unmasked logits the mask's vetoes (P18f's zips fail without the mask); runs go to logs/exp_shieldppomixcoefCOEF_...
# ACTS=false (with COEF > 0): the mask does not act, in the rollouts or the update; it only teaches through the
# term, so this is unshielded PPO from the shipped zip plus the term (runs go to logs/exp_teachmaskmixcoefCOEF_...).
# ACTS=none (COEF 0): no mask at all, plain PPO with the same settings, the control of ACTS=false (logs/exp_plainppomix_...).
# OBST=12: every episode at 12 obstacles (as P18c) instead of the mix; the run folder gets the suffix _12obst.
# WARMUP>0: the first WARMUP agent-steps train the critic's heads only (critic_warmup_steps); suffix _warmupWARMUP.
# P18h (twenty-fifth session): VF (default 0.5, the config's) sets ppo.vf_coef; any other value adds the suffix _vfVF.
# The critic shares MAFC-OA's extractor, so VF is the weight of the value loss's gradient in the actor's features.
# Usage: bash scripts/probes/p18/shield_ppo_mix.sh ALGO TIMESTEPS [SEED] [LR] [COEF] [ACTS] [OBST] [WARMUP] [VF]
#   (ALGO: mafcoa|original;
# resumable: a second call with the same arguments goes on with train --resume)
set -e
cd "$(dirname "$0")/../../.."
ALGO=${1:?algo}; STEPS=${2:?timesteps}; SEED=${3:-8}; LR=${4:-1e-4}; COEF=${5:-0}; ACTS=${6:-true}; OBST=${7:-mix}; WARMUP=${8:-0}; VF=${9:-0.5}
case $ALGO in
  mafcoa|original) ;;
  *) echo "ALGO must be mafcoa or original, not $ALGO" >&2; exit 2 ;;
esac
case $ACTS in
  true|false|none) ;;
  *) echo "ACTS must be true, false or none, not $ACTS" >&2; exit 2 ;;
esac
ROOT=logs/exp_shieldppomix_lr${LR}_s$SEED; LOG=logs/probes/p18f_${ALGO}_lr${LR}_s$SEED.log; coef=""
if [ "$COEF" != 0 ]; then
  ROOT=logs/exp_shieldppomixcoef${COEF}_lr${LR}_s$SEED; LOG=logs/probes/p18g_${ALGO}_coef${COEF}_lr${LR}_s$SEED.log
  coef="--set policy_kwargs.mask_loss_coef=$COEF"
fi
MASK="{}"
if [ "$ACTS" = false ]; then
  ROOT=logs/exp_teachmaskmixcoef${COEF}_lr${LR}_s$SEED; LOG=logs/probes/p18g_teach_${ALGO}_coef${COEF}_lr${LR}_s$SEED.log
  MASK="{acts: false}"
elif [ "$ACTS" = none ]; then
  [ "$COEF" = 0 ] || { echo "ACTS=none takes no COEF" >&2; exit 2; }
  ROOT=logs/exp_plainppomix_lr${LR}_s$SEED; LOG=logs/probes/p18g_plain_${ALGO}_lr${LR}_s$SEED.log
  MASK=null
fi
more=()  # the settings OBST and WARMUP add
case $OBST in
  mix) ;;
  12) ROOT=${ROOT}_12obst; LOG=${LOG%.log}_12obst.log; more=(--set "env_kwargs={n_obstacles: 12}") ;;
  *) echo "OBST must be mix or 12, not $OBST" >&2; exit 2 ;;
esac
if [ "$WARMUP" != 0 ]; then
  ROOT=${ROOT}_warmup$WARMUP; LOG=${LOG%.log}_warmup$WARMUP.log; more+=(--set critic_warmup_steps=$WARMUP)
fi
if [ "$VF" != 0.5 ]; then
  ROOT=${ROOT}_vf$VF; LOG=${LOG%.log}_vf$VF.log; more+=(--set ppo.vf_coef=$VF)
fi
RUN=$ROOT/$ALGO/obstacles-6_1
mkdir -p logs/probes
extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
.venv/bin/python -m sb3_mafcoa train --algo $ALGO --scenario obstacles-6 --log-root $ROOT $extra --no-progress \
  --set seed=$SEED --set n_timesteps=$STEPS --set torch_threads=1 --set eval_freq=50000 --set eval_episodes=30 \
  --set init_from=sb3_mafcoa/checkpoints/${ALGO}_obstacles-6.zip \
  --set "policy_kwargs.safety_mask=$MASK" --set ppo.learning_rate=$LR --set ppo.ent_coef=0.0 $coef "${more[@]}" >> $LOG 2>&1
