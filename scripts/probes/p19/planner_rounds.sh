#!/usr/bin/env bash
# P19 (twenty-sixth session): E92's DAgger rounds after the shipped N-agent student (the planner with the 0.14 teammate
# margin, soft labels 0.05, regret 10, 1500 steps x 8 teams per round at 12 obstacles, 10 epochs, batch 256, symmetry
# augmentation) with EXPERT `planner` (the control) or `planner-shielded` (the same planner's costs with the actions
# the safety mask removes set to inf, so the labels also carry the mask's vetoes). Runs go to
# logs/exp_p19_rounds_EXPERT_sSEED/mafcoa/obstacles-N_1, logs to logs/probes/p19_rounds_EXPERT_sSEED.log; a second call
# goes on with train --resume. Further `--set key=value` after SEED change the run; give such a run a TAG (the
# environment variable), which goes into its folder and log names: logs/exp_p19_rounds_EXPERT_TAG_sSEED.
# Usage: [TAG=name] bash scripts/probes/p19/planner_rounds.sh N EXPERT ROUNDS SEED [--set key=value ...]
set -e
cd "$(dirname "$0")/../../.."
N=${1:?agents}; EXPERT=${2:?planner or planner-shielded}; ROUNDS=${3:?rounds}; SEED=${4:?seed}; shift 4
source scripts/probes/probe_args.sh
check_agents "$N"
check_sets "$@"
[ $# -eq 0 ] || [ -n "$TAG" ] || { echo "a run with --set needs a TAG (TAG=name bash ...)" >&2; exit 2; }
case $EXPERT in planner|planner-shielded) ;; *) echo "EXPERT must be planner or planner-shielded" >&2; exit 2 ;; esac
NAME=rounds_${EXPERT}${TAG:+_$TAG}_s$SEED
ROOT=logs/exp_p19_$NAME; LOG=logs/probes/p19_$NAME.log; RUN=$ROOT/mafcoa/obstacles-${N}_1
mkdir -p logs/probes
extra=(); [ -d $RUN ] && extra=(--resume --run-dir $RUN)
.venv/bin/python -m sb3_mafcoa train --algo mafcoa --scenario obstacles-$N --log-root $ROOT "${extra[@]}" --no-progress \
  --set seed=$SEED --set n_timesteps=0 --set torch_threads=1 \
  --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-$N.zip --set "env_kwargs={n_obstacles: 12}" \
  --set "imitation={expert: $EXPERT, expert_kwargs: {agent_margin: 0.14}, soft_labels: 0.05, regret_weight: 10, iterations: $ROUNDS, steps_per_iteration: 1500, epochs: 10, batch_size: 256, augment_symmetries: true}" \
  "$@" >> $LOG 2>&1
