#!/usr/bin/env bash
# P32 (forty-first session): a scene part fitted at 3 agents (`scene ... --out Z3`) judged on six fresh 300-episode
# sets at 12 obstacles (seeds 84000-89000, none of them the seven sets or the grid the shipped parts were judged on):
# the 3-agent zip as it is, and its part copied to the shipped 6-agent contact checkpoint at scene_threshold 0.5 and
# at P (default 0.12). Writes docs/results/${PREFIX}_fresh_TAG_{3,6,6_tP}.jsonl; the 6-agent copies go to logs/scene/.
# Usage: candidate.sh Z3 TAG [P], e.g. candidate.sh logs/scene/f_epochs12_3.zip f
# P33: SEEDS and PREFIX (default p32) in the environment choose other sets and the files' prefix.
set -euo pipefail
cd "$(dirname "$0")/../../.."
Z3=${1:?usage: candidate.sh Z3 TAG [P]}; TAG=${2:?}; P=${3:-0.12}
PY=${PY:-.venv/bin/python}
SEEDS=${SEEDS:-84000 85000 86000 87000 88000 89000}; PREFIX=${PREFIX:-p32}
C6=sb3_mafcoa/checkpoints/mafcoa-veto2-contact_obstacles-6.zip
$PY -m sb3_mafcoa scene $C6 --scene-from "$Z3" --out logs/scene/${TAG}_6.zip
$PY -m sb3_mafcoa scene $C6 --scene-from "$Z3" --scene-threshold "$P" --out logs/scene/${TAG}_6_t$P.zip
$PY scripts/probes/p23/thresholds.py --model "$Z3" --thresholds 0.5 --seeds $SEEDS \
  > docs/results/${PREFIX}_fresh_${TAG}_3.jsonl
$PY scripts/probes/p23/thresholds.py --model logs/scene/${TAG}_6.zip --thresholds 0.5 --seeds $SEEDS \
  > docs/results/${PREFIX}_fresh_${TAG}_6.jsonl
$PY scripts/probes/p23/thresholds.py --model logs/scene/${TAG}_6_t$P.zip --thresholds 0.5 --seeds $SEEDS \
  > docs/results/${PREFIX}_fresh_${TAG}_6_t$P.jsonl
