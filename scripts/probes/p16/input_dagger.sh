#!/usr/bin/env bash
# P16 (nineteenth session): E92's 6-agent command (E85 + rounds at 12 obstacles, planner with the 0.14 teammate margin,
# index order) with one more input for the student (policy_kwargs.features_extractor_kwargs):
#   ids      E104: one-hot agent ids in the node features (agent_ids); the planner's labels hang on the index order
#            (P10), which the plain student cannot see;
#   context  E105: the receiver's own team_obs row beside each obstacle row (obstacle_context); the obstacle encoder
#            otherwise sees neither the walls the obstacles bounce off nor the obstacles' own velocities.
# The student starts from the shipped E85 with zero columns for the new inputs, so it computes E85 at the start.
# Control: the same command without the option, E92 (seed 8) or E100 (seed 9), under logs/exp_bigrounds_s<SEED>.
# Usage: bash scripts/probes/p16/input_dagger.sh ids|context 3 [SEED]   (option, rounds, seed (default 9)).
# Resumable: rerun the same command, or with more rounds to add rounds to a finished run. Evaluate round R with
#   bash scripts/probes/p15/evaluate.sh 6 R mafcoa logs/exp_<option>_s<SEED> S<SEED><option>
set -e
cd "$(dirname "$0")/../../.."
OPTION=${1:?ids or context}; ROUNDS=${2:?rounds}; SEED=${3:-9}
case $OPTION in
  ids) KWARG=agent_ids ;;
  context) KWARG=obstacle_context ;;
  *) echo "option must be ids or context" >&2; exit 2 ;;
esac
ROOT=logs/exp_${OPTION}_s$SEED; RUN=$ROOT/mafcoa/obstacles-6_1; LOG=logs/probes/p16_${OPTION}_6_s$SEED.log
mkdir -p logs/probes
extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
.venv/bin/python -m sb3_mafcoa train --algo mafcoa --scenario obstacles-6 --log-root $ROOT $extra --set seed=$SEED \
  --set n_timesteps=0 --set final_eval_episodes=10 --set torch_threads=1 \
  --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --set "env_kwargs={n_obstacles: 12}" \
  --set policy_kwargs.features_extractor_kwargs.$KWARG=true \
  --set "imitation={expert: planner, expert_kwargs: {agent_margin: 0.14}, soft_labels: 0.05, regret_weight: 10, iterations: $ROUNDS, steps_per_iteration: 1500, epochs: 10, batch_size: 256, augment_symmetries: true}" \
  >> $LOG 2>&1
