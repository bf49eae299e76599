#!/usr/bin/env bash
# P32 (forty-first session): P31's original-method twin (scripts/probes/p31/original_scene.sh: its own veto head,
# the shipped contact part copied) with the scene part, and its threshold, of the shipped MAFC-OA scene checkpoint of
# the same team size (P32's part: 0.5 at 3 agents, 0.12 at 6); the seven sets and the grid as
# docs/results/p32_sets_original{N}_scene.jsonl and table1_p32_original{N}_scene.*. Usage: original_scene.sh N
# P33: PREFIX (default p32) names the files and the twin's zip (logs/scene/original{N}_scene_PREFIX.zip).
set -euo pipefail
cd "$(dirname "$0")/../../.."
N=${1:?usage: original_scene.sh N}
SCENE=sb3_mafcoa/checkpoints/$([ "$N" = 3 ] && echo mafcoa-veto-scene_obstacles-3 || echo mafcoa-veto2-scene_obstacles-6).zip
P=${PREFIX:-p32}
SCENE=$SCENE OUT=original${N}_scene_$P PREFIX=$P bash scripts/probes/p31/original_scene.sh "$N"
