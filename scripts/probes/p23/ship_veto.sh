#!/usr/bin/env bash
# P23 (thirty-second session): ship the shipped MAFC-OA students with a learned veto head (the `veto` command's
# defaults; deterministic, so the zips' weights equal logs/veto/mafcoa_obstacles-N.zip's from veto_eval.sh's fits) as
# sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-{6,3}.zip with manifest entries (one after the other: both write the
# manifest).
set -e
cd "$(dirname "$0")/../../.."
for n in 6 3; do
  .venv/bin/python -m sb3_mafcoa veto sb3_mafcoa/checkpoints/mafcoa_obstacles-$n.zip --ship mafcoa-veto_obstacles-$n
done
