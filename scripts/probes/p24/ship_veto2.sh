#!/usr/bin/env bash
# P24 (thirty-third session): ship the shipped 6-agent MAFC-OA student with a two-part learned veto head (obstacle
# part and teammate part, 256-256, 15 epochs a fit, reading the actor features and the linked teammates' states; the
# `veto` command's other defaults; deterministic, so the zip's weights equal logs/veto/veto6_two_big.zip's from
#   bash scripts/probes/p24/veto_variant.sh veto6_two_big 6 --set 'labels={teammates: reach}' \
#     --set inputs=features+neighbours --set 'net_arch=[256,256]' --epochs 15)
# as sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip with a manifest entry, then evaluate it on the Table 1 grid
# (docs/results/table1_veto2_6.{json,md}).
set -e
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python
$PY -m sb3_mafcoa veto sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --ship mafcoa-veto2_obstacles-6 \
  --set 'labels={teammates: reach}' --set inputs=features+neighbours --set 'net_arch=[256,256]' --epochs 15
$PY -m sb3_mafcoa table --model mafcoa_veto2=sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip --agents 6 \
  --no-classical --out docs/results/table1_veto2_6
