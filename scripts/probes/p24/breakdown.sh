#!/usr/bin/env bash
# P24 (thirty-third session): failures by cause (P18's breakdown: obstacle contact, teammate contact only, clean
# timeout) for a checkpoint as saved, on 300 episodes at 12 obstacles from each of seeds 20000, 7100 and 40000.
# Usage: breakdown.sh MODEL.zip N OUT_PREFIX, e.g.
#   breakdown.sh logs/veto/veto6_nbr_full.zip 6 docs/results/p24_veto6_nbr_full_causes
# writes OUT_PREFIX_<SEED>.json.
set -e
cd "$(dirname "$0")/../../.."
M=${1:?usage: breakdown.sh MODEL N OUT_PREFIX}; N=${2:?}; OUT=${3:?}
for s in 20000 7100 40000; do
  .venv/bin/python scripts/probes/p18/masked_eval.py --model "$M" --scenario obstacles-$N --seed $s --episodes 300 \
    --out "${OUT}_$s.json"
done
