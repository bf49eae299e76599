#!/usr/bin/env bash
# P29 (thirty-eighth session): ship the best unshielded checkpoints with a learned contact part added to their veto
# heads (`python -m sb3_mafcoa contact`, the defaults: 4,000,000 synthetic rows, 30 epochs, seed 0; about 11-13 min
# each on one core), then evaluate each with scripts/probes/p29/evaluate_contact.sh.
#   mafcoa-veto2_obstacles-6 -> mafcoa-veto2-contact_obstacles-6
#   mafcoa-veto_obstacles-3  -> mafcoa-veto-contact_obstacles-3
set -e
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python
$PY -m sb3_mafcoa contact sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip --ship mafcoa-veto2-contact_obstacles-6
$PY -m sb3_mafcoa contact sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-3.zip --ship mafcoa-veto-contact_obstacles-3
bash scripts/probes/p29/evaluate_contact.sh mafcoa-veto2-contact_obstacles-6 6
bash scripts/probes/p29/evaluate_contact.sh mafcoa-veto-contact_obstacles-3 3
