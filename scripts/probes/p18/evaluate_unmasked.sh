#!/usr/bin/env bash
# P18g (twenty-fourth session): a checkpoint trained under the mask, evaluated without it: `shield --remove` writes an
# unmasked copy (same weights; logs/probes/p18g/NAME.zip), then evaluate_zip.sh runs on it (probe seeds; with full,
# also P15's three seed sets). NAME should say "unmasked" (e.g. P18g_coef1_s8_unmasked).
# Usage: bash scripts/probes/p18/evaluate_unmasked.sh ZIP N NAME [probe|full]   (skips what is already written)
set -e
cd "$(dirname "$0")/../../.."
ZIP=${1:?zip}; N=${2:?agents}; NAME=${3:?name}; STAGE=${4:-probe}
[ -f "$ZIP" ] || { echo "no checkpoint $ZIP" >&2; exit 2; }
mkdir -p logs/probes/p18g
COPY=logs/probes/p18g/$NAME.zip
[ -f $COPY ] || .venv/bin/python -m sb3_mafcoa shield "$ZIP" --remove --out $COPY
bash scripts/probes/p18/evaluate_zip.sh $COPY $N $NAME $STAGE
