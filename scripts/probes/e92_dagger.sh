#!/usr/bin/env bash
# E92's 6-agent command (thirteenth session): the shipped E85 + DAgger rounds at 12 obstacles, the planner with the
# 0.14 teammate margin in index order, soft labels 0.05, regret weight 10, symmetry augmentation; shared by the
# probes that change one thing in it (p16/input_dagger.sh, p17/rollout_dagger.sh).
# Usage: bash scripts/probes/e92_dagger.sh ROOT LOG SEED ROUNDS "IMITATION_KEYS" [train args...]
#   IMITATION_KEYS: extra `imitation` entries ("" for none), e.g. "learner_actions: argmax"; train args are passed on,
#   e.g. --set policy_kwargs.features_extractor_kwargs.agent_ids=true. Resumes the run under ROOT where it exists.
set -e
cd "$(dirname "$0")/../.."
ROOT=${1:?root}; LOG=${2:?log}; SEED=${3:?seed}; ROUNDS=${4:?rounds}; KEYS=${5-}; shift 5
RUN=$ROOT/mafcoa/obstacles-6_1
mkdir -p "$(dirname "$LOG")"
extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
.venv/bin/python -m sb3_mafcoa train --algo mafcoa --scenario obstacles-6 --log-root $ROOT $extra --set seed=$SEED \
  --set n_timesteps=0 --set final_eval_episodes=10 --set torch_threads=1 \
  --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --set "env_kwargs={n_obstacles: 12}" \
  --set "imitation={expert: planner, expert_kwargs: {agent_margin: 0.14}, soft_labels: 0.05, regret_weight: 10, iterations: $ROUNDS, steps_per_iteration: 1500, epochs: 10, batch_size: 256, augment_symmetries: true${KEYS:+, $KEYS}}" \
  "$@" >> $LOG 2>&1
