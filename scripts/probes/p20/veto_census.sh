#!/usr/bin/env bash
# P20 (twenty-seventh session): veto_census.py on the probe seeds (300 episodes from 20000, 12 obstacles) for E85 and
# two planner-rounds students, each scored by the shipped 6-agent mask: docs/results/p20_veto_census.jsonl.
set -e
cd "$(dirname "$0")/../../.."
R=logs/exp_p19_rounds
SHIELD=sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip
for zip in sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
  ${R}_planner-shielded_s8/mafcoa/obstacles-6_1/checkpoints/imitation_round_3.zip \
  ${R}_planner_s9/mafcoa/obstacles-6_1/checkpoints/imitation_round_2.zip; do
  .venv/bin/python scripts/probes/p20/veto_census.py --model $zip --shield $SHIELD --scenario obstacles-6
done > docs/results/p20_veto_census.jsonl
