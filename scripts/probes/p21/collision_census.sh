#!/usr/bin/env bash
# P21 (thirtieth session): collision_census.py on the probe seeds (300 episodes from 20000, 12 obstacles) for E85
# and three collision-weighted round students, each scored by the shipped 6-agent mask, two at once:
# docs/results/p21_collision_census.jsonl (E85 first, then the students in the order below).
set -e
cd "$(dirname "$0")/../../.."
T=logs/exp_p19_teacher6_lr1e-4_cw30; P=logs/exp_p19_rounds_planner_cw30
SHIELD=sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip
zips=(sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip
  ${T}_s8/mafcoa/obstacles-6_1/checkpoints/imitation_round_2.zip
  ${T}_s9/mafcoa/obstacles-6_1/checkpoints/imitation_round_2.zip
  ${P}_s9/mafcoa/obstacles-6_1/checkpoints/imitation_round_2.zip)
tmp=$(mktemp -d)
census() { OMP_NUM_THREADS=1 .venv/bin/python scripts/probes/p21/collision_census.py --model "$1" --shield $SHIELD \
  --scenario obstacles-6 > "$2"; }
for i in 0 2; do
  census "${zips[$i]}" $tmp/$i & first=$!
  census "${zips[$((i + 1))]}" $tmp/$((i + 1)); wait $first  # set -e: either census failing stops the script
done
cat $tmp/0 $tmp/1 $tmp/2 $tmp/3 > docs/results/p21_collision_census.jsonl
rm -r $tmp
cat docs/results/p21_collision_census.jsonl
