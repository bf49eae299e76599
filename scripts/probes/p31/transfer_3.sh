#!/usr/bin/env bash
# P31: the 6-agent scene nets of P30 (fitted on single-agent synthetic scenes, so team-size free) wired into the
# shipped 3-agent contact checkpoint, on the seven probe sets and the Table 1 grid, beside the checkpoint alone.
set -euo pipefail
PY=${PY:-.venv/bin/python}
R=docs/results
$PY scripts/probes/p23/thresholds.py --model sb3_mafcoa/checkpoints/mafcoa-veto-contact_obstacles-3.zip \
  --thresholds 0.5 --seeds 60000 61000 62000 63000 > $R/p31_sets_veto3_contact_fresh.jsonl
for run in b c d; do
  extra=""; [ $run = c ] && extra="--width 64 --attention 1"
  $PY scripts/probes/p30/scene_net.py --agents 3 --load $R/p30_nets/p30_scene_$run.pt $extra --test-episodes 0 \
    --loops scene+head:removals scene:removals --seeds 20000 7100 40000 60000 61000 62000 63000 \
    --out $R/p31_scene_net_${run}_on3.jsonl
  $PY scripts/probes/p30/scene_grid.py --agents 3 --load $R/p30_nets/p30_scene_$run.pt $extra \
    --out $R/p31_scene_grid_${run}_on3.jsonl
done
