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
bash scripts/probes/e92_dagger.sh logs/exp_${OPTION}_s$SEED logs/probes/p16_${OPTION}_6_s$SEED.log $SEED $ROUNDS "" \
  --set policy_kwargs.features_extractor_kwargs.$KWARG=true
