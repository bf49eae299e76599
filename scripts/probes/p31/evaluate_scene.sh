#!/usr/bin/env bash
# P31 (fortieth session): a checkpoint with a scene part on the seven 300-episode sets at 12 obstacles (seeds 20000,
# 7100, 40000, 60000-63000; P18's failures by cause: docs/results/p31_sets_TAG.jsonl) and the Table 1 grid (100
# episodes a cell from seed 1000: docs/results/table1_p31_TAG.{json,md}).
# Usage: evaluate_scene.sh ZIP N TAG, e.g. evaluate_scene.sh sb3_mafcoa/checkpoints/mafcoa-veto-scene_obstacles-3.zip 3 veto3_scene
# PREFIX=p32 names the files p32_sets_TAG.jsonl and table1_p32_TAG.* instead (later sessions).
set -euo pipefail
cd "$(dirname "$0")/../../.."
M=${1:?usage: evaluate_scene.sh ZIP N TAG}; N=${2:?}; TAG=${3:?}
PY=${PY:-.venv/bin/python}
P=${PREFIX:-p31}
$PY scripts/probes/p23/thresholds.py --model "$M" --thresholds 0.5 \
  --seeds 20000 7100 40000 60000 61000 62000 63000 | tee docs/results/${P}_sets_$TAG.jsonl
$PY -m sb3_mafcoa table --model "$TAG=$M" --agents "$N" --no-classical --out docs/results/table1_${P}_$TAG
