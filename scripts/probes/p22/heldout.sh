#!/usr/bin/env bash
# P22 (thirty-first session): the round-1 checkpoints of density_round1.sh at 12 and 24 obstacles (seeds 8-13), and
# P21's 8x-rows round-2 students (seeds 8, 9), on 300 episodes at 12 obstacles from SEED (7100: the held-out set of
# E85's docs/results/fresh300_12obst_E85, 0.72; 40000: a set no earlier probe used), two at once, each into
# docs/results/p22_fresh300_<SEED>_<arm>_s<seed>.json (skipped where written); at 40000 also E85 itself
# (docs/results/p22_fresh300_40000_E85).
# Usage: bash scripts/probes/p22/heldout.sh SEED
set -e
cd "$(dirname "$0")/../../.."
SEED=${1:?first episode seed}
R=logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30
one() {  # ARM SEED RUN_SUFFIX ROUND
  local out=docs/results/p22_fresh300_${SEED}_$1_s$2
  [ -f $out.json ] || OMP_NUM_THREADS=1 .venv/bin/python -m sb3_mafcoa evaluate --scenario obstacles-6 --obstacles 12 \
    --seed $SEED --episodes 300 --out $out --model $R$3_s$2/mafcoa/obstacles-6_1/checkpoints/imitation_round_$4.zip
}
for s in 8 9 10 11 12 13; do
  one o24 $s _o24 1 & first=$!
  one o12 $s "" 1; wait $first  # set -e: either failing stops the script
done
one envs64_r2 8 _envs64 2 & first=$!
one envs64_r2 9 _envs64 2; wait $first
E85_OUT=docs/results/p22_fresh300_${SEED}_E85
[ "$SEED" != 40000 ] || [ -f $E85_OUT.json ] || .venv/bin/python -m sb3_mafcoa evaluate --scenario obstacles-6 \
  --obstacles 12 --seed $SEED --episodes 300 --out $E85_OUT --model sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip
