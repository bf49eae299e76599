#!/usr/bin/env bash
# P23 (thirty-second session): the learned veto head on the shipped original-method student of N agents (3: E78,
# 6: E75), the control for whether the head's gain is MAFC-OA's: `python -m sb3_mafcoa veto` with its defaults into
# logs/veto/original_obstacles-N.zip, then the Table 1 grid (docs/results/table1_veto_original_N) and 300 episodes at
# 12 obstacles from seeds 20000, 7100 and 40000 with and without the head
# (docs/results/p23_{veto,plain}_original_12obst_N_<SEED>). Usage: veto_original.sh N
set -e
cd "$(dirname "$0")/../../.."
N=${1:?usage: veto_original.sh N (3 or 6)}
PY=.venv/bin/python
S=sb3_mafcoa/checkpoints/original_obstacles-$N.zip
M=logs/veto/original_obstacles-$N.zip
$PY -m sb3_mafcoa veto $S --out $M | tee docs/results/p23_veto_original${N}_fit.log
cp logs/veto/original_obstacles-$N.json docs/results/p23_veto_original${N}_fit.json
$PY -m sb3_mafcoa table --model "original_veto=$M" --agents $N --no-classical --out docs/results/table1_veto_original_$N
for s in 20000 7100 40000; do
  for arm in veto plain; do
    model=$M; [ $arm = plain ] && model=$S
    $PY -m sb3_mafcoa evaluate --model $model --scenario obstacles-$N --obstacles 12 --seed $s --episodes 300 \
      --out docs/results/p23_${arm}_original_12obst_${N}_$s
  done
done
