#!/usr/bin/env bash
# P18f: closed-loop evaluation of one checkpoint (a shielded zip carries its mask) on P18's probe seeds (300 episodes
# from 20000 at 12 obstacles, failures by cause; the seeds candidates are chosen on) and, with STAGE=full, on P15's
# three seed sets (300 fresh 12-obstacle episodes from 7100, the Table 1 grid from 1000, the selection set from 7000).
# Usage: bash scripts/probes/p18/evaluate_zip.sh ZIP N NAME [probe|full]   (skips what is already written)
set -e
cd "$(dirname "$0")/../../.."
ZIP=${1:?zip}; N=${2:?agents}; NAME=${3:?name}; STAGE=${4:-probe}
[ -f "$ZIP" ] || { echo "no checkpoint $ZIP" >&2; exit 2; }
PY=.venv/bin/python
mkdir -p logs/probes
PROBE=logs/probes/p18f_probe_$NAME.log
[ -s $PROBE ] || $PY scripts/probes/p18/masked_eval.py --model $ZIP --scenario obstacles-$N --obstacles 12 --seed 20000 \
  --episodes 300 > $PROBE 2>&1
cat $PROBE
[ $STAGE = full ] || exit 0
bash scripts/probes/seed_sets.sh $ZIP $N $NAME fresh300_12obst_${N}_$NAME table1_planner_$NAME selection_$NAME
