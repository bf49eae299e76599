#!/usr/bin/env bash
# P19 (twenty-sixth session): DAgger rounds after the shipped N-agent MAFC-OA student (N=6: E85, N=3: E86) with the
# shipped *shielded* student (the same weights behind the safety mask) as the expert: `imitation.expert: checkpoint`,
# soft labels at temperature 1, so the targets are the shielded student's own action distribution on the learner's
# states (its mask's removed actions get 0). The network learns the mask's vetoes and keeps its other choices; the
# result is evaluated without a mask. Rounds at 12 obstacles, E92's sizes (1500 steps x 8 teams per round, 10 epochs,
# batch 256), no symmetry augmentation (the teacher network is not exactly symmetric). Further `--set key=value`
# after SEED change the run (NAME tells runs apart). Runs go to logs/exp_p19_NAME_sSEED/mafcoa/obstacles-N_1, logs to
# logs/probes/p19_NAME_sSEED.log; a second call with the same arguments goes on with train --resume.
# Usage: bash scripts/probes/p19/mask_teacher.sh N NAME ROUNDS SEED [--set key=value ...]
set -e
cd "$(dirname "$0")/../../.."
N=${1:?agents}; NAME=${2:?name}; ROUNDS=${3:?rounds}; SEED=${4:?seed}; shift 4
source scripts/probes/probe_args.sh
check_agents "$N"
check_sets "$@"
ROOT=logs/exp_p19_${NAME}_s$SEED; LOG=logs/probes/p19_${NAME}_s$SEED.log; RUN=$ROOT/mafcoa/obstacles-${N}_1
TEACHER=sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-$N.zip
mkdir -p logs/probes
extra=(); [ -d $RUN ] && extra=(--resume --run-dir $RUN)
.venv/bin/python -m sb3_mafcoa train --algo mafcoa --scenario obstacles-$N --log-root $ROOT "${extra[@]}" --no-progress \
  --set seed=$SEED --set n_timesteps=0 --set torch_threads=1 \
  --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-$N.zip --set policy_kwargs.safety_mask=null \
  --set "env_kwargs={n_obstacles: 12}" \
  --set "imitation={expert: checkpoint, expert_kwargs: {path: $TEACHER}, soft_labels: 1.0, iterations: $ROUNDS, steps_per_iteration: 1500, epochs: 10, batch_size: 256}" \
  "$@" >> $LOG 2>&1
