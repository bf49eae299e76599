#!/usr/bin/env bash
# P31: a saved P30 scene net with the no-sensed-obstacle gate, joined with the shipped checkpoint's flags, on the
# seven probe sets and the Table 1 grid. Usage: gated.sh AGENTS RUN [NET_FLAGS...]
set -euo pipefail
PY=${PY:-.venv/bin/python}
R=docs/results
agents=$1; run=$2; shift 2
net=${NET:-$R/p30_nets/p30_scene_$run.pt}
$PY scripts/probes/p30/scene_grid.py --agents "$agents" --load "$net" --gate "$@" \
  --out $R/p31_scene_grid_${run}_gate_on$agents.jsonl
$PY scripts/probes/p30/scene_net.py --agents "$agents" --load "$net" --gate "$@" --test-episodes 0 \
  --loops scene+head:removals --seeds 20000 7100 40000 60000 61000 62000 63000 \
  --out $R/p31_scene_net_${run}_gate_on$agents.jsonl
