#!/usr/bin/env bash
# P23 (thirty-second session): the shipped MAFC-OA student of N agents (3 or 6) with a learned veto head in its policy
# (sb3_mafcoa.veto), fitted by
#   python -m sb3_mafcoa veto sb3_mafcoa/checkpoints/mafcoa_obstacles-N.zip --out logs/veto/mafcoa_obstacles-N.zip
# (defaults: round 0 1000 episodes each at 24 and 12 obstacles, two refit rounds of 1000 at 12, seeds from 50000).
# Usage: veto_eval.sh N. Evaluates it on the Table 1 grid (seeds 1000.., 100 a cell) and on 300 episodes at 12
# obstacles from seeds 20000, 7100 and 40000; for N=3 also the student without the head on 20000.. and 40000.. (E85's
# are in P22's results, E86's 7100.. in docs/results/fresh300_12obst_3_E86). Writes docs/results/table1_veto_N.{json,md},
# docs/results/p23_veto_12obst_N_<SEED>.{json,md} and p23_plain_12obst_3_<SEED>.{json,md}.
set -e
cd "$(dirname "$0")/../../.."
N=${1:?usage: veto_eval.sh N (3 or 6)}
PY=.venv/bin/python
M=logs/veto/mafcoa_obstacles-$N.zip
$PY -m sb3_mafcoa table --model "mafcoa_veto=$M" --agents $N --no-classical --out docs/results/table1_veto_$N
for s in 20000 7100 40000; do
  $PY -m sb3_mafcoa evaluate --model $M --scenario obstacles-$N --obstacles 12 --seed $s --episodes 300 \
    --out docs/results/p23_veto_12obst_${N}_$s
done
if [ "$N" = 3 ]; then for s in 20000 40000; do
  $PY -m sb3_mafcoa evaluate --model sb3_mafcoa/checkpoints/mafcoa_obstacles-3.zip --scenario obstacles-3 \
    --obstacles 12 --seed $s --episodes 300 --out docs/results/p23_plain_12obst_3_$s
done; fi
