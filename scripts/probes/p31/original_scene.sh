#!/usr/bin/env bash
# P31: the original method's equal-budget twin with the same learned parts as the shipped MAFC-OA scene checkpoints:
# a veto head fitted on its own rollouts (veto defaults, as P29 fitted it), the shipped contact part copied (P29's
# with_contact.py; the part does not depend on the policy or the team size), the shipped scene part copied
# (scene --scene-from), then the seven sets and the Table 1 grid (evaluate_scene.sh). Usage: original_scene.sh N
set -euo pipefail
cd "$(dirname "$0")/../../.."
N=${1:?usage: original_scene.sh N}
PY=${PY:-.venv/bin/python}
mkdir -p logs/veto logs/contact logs/scene
CONTACT=sb3_mafcoa/checkpoints/$([ "$N" = 3 ] && echo mafcoa-veto-contact_obstacles-3 || echo mafcoa-veto2-contact_obstacles-6).zip
SCENE=${SCENE:-sb3_mafcoa/checkpoints/mafcoa-veto-scene_obstacles-3.zip}  # P32 gives its own (env)
OUT=${OUT:-original${N}_scene}
[ -f logs/veto/original_obstacles-$N.zip ] || \
  $PY -m sb3_mafcoa veto sb3_mafcoa/checkpoints/original_obstacles-$N.zip --out logs/veto/original_obstacles-$N.zip
$PY scripts/probes/p29/with_contact.py --model logs/veto/original_obstacles-$N.zip --contact-from $CONTACT \
  --out logs/contact/original${N}_contact.zip
$PY -m sb3_mafcoa scene logs/contact/original${N}_contact.zip --scene-from $SCENE --out logs/scene/$OUT.zip
bash scripts/probes/p31/evaluate_scene.sh logs/scene/$OUT.zip $N original${N}_scene
