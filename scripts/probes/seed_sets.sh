#!/usr/bin/env bash
# The three seed sets P15-P18 evaluate a 6- or 3-agent checkpoint on, each skipped where its file is written:
# 300 fresh 12-obstacle episodes (seeds 7100..), the Table 1 grid (1000..) and the selection set (7000..).
# Usage: bash scripts/probes/seed_sets.sh ZIP N NAME FRESH_STEM TABLE_STEM SELECT_STEM   (stems under docs/results)
set -e
cd "$(dirname "$0")/../.."
ZIP=${1:?zip}; N=${2:?agents}; NAME=${3:?name}; FRESH=${4:?}; TABLE=${5:?}; SELECT=${6:?}
PY=.venv/bin/python
[ -f docs/results/$FRESH.json ] || $PY -m sb3_mafcoa evaluate --model $ZIP --scenario obstacles-$N \
  --obstacles 12 --seed 7100 --episodes 300 --out docs/results/$FRESH
[ -f docs/results/$TABLE.json ] || $PY -m sb3_mafcoa table --model $NAME=$ZIP --agents $N \
  --no-classical --out docs/results/$TABLE
[ -f docs/results/$SELECT.json ] || $PY -m sb3_mafcoa select $NAME=$ZIP --scenario obstacles-$N \
  --out docs/results/$SELECT
