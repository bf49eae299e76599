#!/usr/bin/env bash
# P18: closed-loop evaluation, with the safety mask, of round R of a shield_dagger.sh run, on P15's three seed sets
# (300 fresh 12-obstacle episodes from 7100, the Table 1 grid from 1000, the selection set from 7000). The "plain"
# arm's rounds have no mask, so a shielded copy (python -m sb3_mafcoa shield, the mask's defaults) is evaluated,
# under logs/exp_plainshielded_s<SEED>. Usage: bash scripts/probes/p18/evaluate_shielded.sh shield|plain R [SEED]
set -e
cd "$(dirname "$0")/../../.."
ARM=${1:?shield or plain}; R=${2:?round}; SEED=${3:-8}
ROUND=mafcoa/obstacles-6_1/checkpoints/imitation_round_$R.zip
case $ARM in
  shield) ROOT=logs/exp_shield_s$SEED ;;
  plain)
    ROOT=logs/exp_plainshielded_s$SEED
    [ -f $ROOT/$ROUND ] || .venv/bin/python -m sb3_mafcoa shield logs/exp_plain_s$SEED/$ROUND --out $ROOT/$ROUND ;;
  *) echo "arm must be shield or plain" >&2; exit 2 ;;
esac
bash scripts/probes/p15/evaluate.sh 6 $R mafcoa $ROOT S${SEED}${ARM}shielded
