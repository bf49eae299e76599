#!/usr/bin/env bash
# P18 (twenty-first session): E92's 6-agent command (E85 + rounds at 12 obstacles) with the safety mask in the
# student's policy (policy_kwargs.safety_mask: {}, sb3_mafcoa.safety's defaults), so the learner's rounds roll out
# the shielded policy and the planner labels the states it visits; the loss reads the unmasked logits. The control
# is the same command without the mask (arm "plain", a rerun of E92 at seed 8), evaluated with the mask added
# afterwards (python -m sb3_mafcoa shield). Round 1 follows the planner in both arms.
# Usage: bash scripts/probes/p18/shield_dagger.sh shield|plain ROUNDS [SEED]   (resumable: rerun the same command)
set -e
cd "$(dirname "$0")/../../.."
ARM=${1:?shield or plain}; ROUNDS=${2:?rounds}; SEED=${3:-8}
case $ARM in
  shield) EXTRA=(--set "policy_kwargs.safety_mask={}") ;;
  plain) EXTRA=() ;;
  *) echo "arm must be shield or plain" >&2; exit 2 ;;
esac
bash scripts/probes/e92_dagger.sh logs/exp_${ARM}_s$SEED logs/probes/p18_${ARM}_6_s$SEED.log $SEED $ROUNDS "" "${EXTRA[@]}"
