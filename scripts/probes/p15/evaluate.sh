#!/usr/bin/env bash
# P15: closed-loop evaluation of one round of an orders_dagger.sh run, on the same seed sets as E92/E93:
# the selection set (seeds 7000..), the Table 1 grid (seeds 1000..) and 300 fresh 12-obstacle episodes (7100..).
# Usage: bash scripts/probes/p15/evaluate.sh 6 3 [mafcoa|original [ROOT TAG]]   (agents, round, algo; a run under another
# log root, e.g. the control's: ... 6 2 mafcoa logs/exp_bigrounds_s8 E92). Skips what is already written.
set -e
cd "$(dirname "$0")/../../.."
N=${1:?agents}; R=${2:?round}; ALGO=${3:-mafcoa}; ROOT=${4:-logs/exp_orders_s8}; TAG=${5:-P15}
ZIP=$ROOT/$ALGO/obstacles-${N}_1/checkpoints/imitation_round_$R.zip
[ -f "$ZIP" ] || { echo "no checkpoint $ZIP" >&2; exit 2; }
NAME=${TAG}_${N}_r$R; [ $ALGO = mafcoa ] || NAME=${TAG}_${ALGO}_${N}_r$R
TABLE=table1_planner_orders_${ALGO}_r${R}_$N; SELECT=selection_seventeenth_$NAME
[ $TAG = P15 ] || { TABLE=table1_planner_${NAME}; SELECT=selection_$NAME; }
bash scripts/probes/seed_sets.sh $ZIP $N $NAME fresh300_12obst_${N}_$NAME $TABLE $SELECT
