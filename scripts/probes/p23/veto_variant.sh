#!/usr/bin/env bash
# P23 (thirty-second session): a variant of the learned veto head for the shipped N-agent MAFC-OA student, fitted by
# `python -m sb3_mafcoa veto` with the given flags into logs/veto/NAME.zip, then evaluated on 300 episodes at 12
# obstacles from seeds 20000, 7100 and 40000 (docs/results/p23_NAME_12obst_<SEED>.{json,md}); the fit's log and
# figures per round go to docs/results/p23_NAME_fit.{log,json}.
# Usage: veto_variant.sh NAME N [veto flags...], e.g. veto_variant.sh veto6_seed1 6 --seed 1
# PREFIX (default p23) names the output files' prefix; scripts/probes/p24/veto_variant.sh sets it to p24.
set -e
cd "$(dirname "$0")/../../.."
NAME=${1:?usage: veto_variant.sh NAME N [flags]}; N=${2:?usage: veto_variant.sh NAME N [flags]}; shift 2
PY=.venv/bin/python
P=${PREFIX:-p23}
M=logs/veto/$NAME.zip
$PY -m sb3_mafcoa veto sb3_mafcoa/checkpoints/mafcoa_obstacles-$N.zip --out $M "$@" | tee docs/results/${P}_${NAME}_fit.log
cp logs/veto/$NAME.json docs/results/${P}_${NAME}_fit.json
for s in 20000 7100 40000; do
  $PY -m sb3_mafcoa evaluate --model $M --scenario obstacles-$N --obstacles 12 --seed $s --episodes 300 \
    --out docs/results/${P}_${NAME}_12obst_$s
done
