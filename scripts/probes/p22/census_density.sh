#!/usr/bin/env bash
# P22 (thirty-first session): how many fatal choices (the safety mask's obstacle-part vetoes, P21) the shipped 6-agent
# student E85 makes per episode at 12 and at 24 obstacles: P21's collision_census.py on 100 episodes from seed 20000,
# the two obstacle counts at once, into docs/results/p22_census_density.jsonl (12 first).
set -e
cd "$(dirname "$0")/../../.."
SHIELD=sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip
E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip
tmp=$(mktemp -d)
census() { OMP_NUM_THREADS=1 .venv/bin/python scripts/probes/p21/collision_census.py --model $E85 --shield $SHIELD \
  --scenario obstacles-6 --obstacles "$1" --episodes 100 --seed 20000 > $tmp/$1; }
census 12 & first=$!
census 24; wait $first  # set -e: either census failing stops the script
cat $tmp/12 $tmp/24 > docs/results/p22_census_density.jsonl
rm -r $tmp
cat docs/results/p22_census_density.jsonl
