#!/usr/bin/env bash
# P17 (twentieth session): E92's 6-agent command (E85 + rounds at 12 obstacles, planner with the 0.14 teammate
# margin, index order) with other rollouts in the learner's rounds (imitation.learner_actions / expert_share):
#   argmax  E106-E107: the learner acts by its argmax, not a sample, so the new rows are the states that the
#           evaluated (deterministic) policy visits; E85's sampled success at 12 obstacles is 0.49 against its
#           argmax's 0.67, so the sampled rounds label many states the evaluated policy never reaches;
#   mixed   E108-E109: the learner (sampled, as in the control) on half the teams and the planner on the other
#           half, so every round also stores the planner's own states beside the learner's.
# Round 1 follows the planner, as in the control, so it is the control's round 1 with the same seed.
# Controls: E92 (seed 8) and E103 (seed 10) under logs/exp_bigrounds_s<SEED>.
# Usage: bash scripts/probes/p17/rollout_dagger.sh argmax|mixed 3 [SEED]   (arm, rounds, seed (default 8)).
# Resumable: rerun the same command. Evaluate round R with
#   bash scripts/probes/p15/evaluate.sh 6 R mafcoa logs/exp_<arm>_s<SEED> S<SEED><arm>
set -e
cd "$(dirname "$0")/../../.."
ARM=${1:?argmax or mixed}; ROUNDS=${2:?rounds}; SEED=${3:-8}
case $ARM in
  argmax) ROLLOUT="learner_actions: argmax" ;;
  mixed) ROLLOUT="learner_actions: sampled, expert_share: 0.5" ;;
  *) echo "arm must be argmax or mixed" >&2; exit 2 ;;
esac
bash scripts/probes/e92_dagger.sh logs/exp_${ARM}_s$SEED logs/probes/p17_${ARM}_6_s$SEED.log $SEED $ROUNDS "$ROLLOUT"
