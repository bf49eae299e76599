#!/usr/bin/env bash
# P32 (forty-first session): P31's original-method twin (scripts/probes/p31/original_scene.sh: its own veto head,
# the shipped contact part copied) with the scene part, and its threshold, of the shipped MAFC-OA scene checkpoint of
# the same team size (P32's part: 0.5 at 3 agents, 0.12 at 6); the seven sets and the grid as
# docs/results/p32_sets_original{N}_scene.jsonl and table1_p32_original{N}_scene.*. Usage: original_scene.sh N
set -euo pipefail
cd "$(dirname "$0")/../../.."
N=${1:?usage: original_scene.sh N}
PY=${PY:-.venv/bin/python}
mkdir -p logs/veto logs/contact logs/scene
CONTACT=sb3_mafcoa/checkpoints/$([ "$N" = 3 ] && echo mafcoa-veto-contact_obstacles-3 || echo mafcoa-veto2-contact_obstacles-6).zip
SCENE=sb3_mafcoa/checkpoints/$([ "$N" = 3 ] && echo mafcoa-veto-scene_obstacles-3 || echo mafcoa-veto2-scene_obstacles-6).zip
[ -f logs/veto/original_obstacles-$N.zip ] || \
  $PY -m sb3_mafcoa veto sb3_mafcoa/checkpoints/original_obstacles-$N.zip --out logs/veto/original_obstacles-$N.zip
[ -f logs/contact/original${N}_contact.zip ] || \
  $PY scripts/probes/p29/with_contact.py --model logs/veto/original_obstacles-$N.zip --contact-from $CONTACT \
    --out logs/contact/original${N}_contact.zip
$PY -m sb3_mafcoa scene logs/contact/original${N}_contact.zip --scene-from $SCENE --out logs/scene/original${N}_scene_p32.zip
PREFIX=p32 bash scripts/probes/p31/evaluate_scene.sh logs/scene/original${N}_scene_p32.zip $N original${N}_scene
