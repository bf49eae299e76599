#!/usr/bin/env bash
# P14b: as p14_after.sh with a 5x larger jitter (a tenth of a step) and 4 draws; resumable
set -e
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python
RUN=logs/exp_bigrounds_s8/mafcoa/obstacles-3_1
P=logs/probes
O=$P/p14_smooth2_j10
for part in 0 1; do
  $PY scripts/probes/smooth_labels.py --run-dir $RUN --rounds 2 --jitter 0.1 --draws 4 \
    --out $O --part $part --parts 2 > $P/p14b_smooth_part$part.log 2>&1 &
done
wait
$PY scripts/probes/smooth_labels.py --run-dir $RUN --rounds 2 --jitter 0.1 --draws 4 --out $O --merge > $P/p14b_smooth_merge.log 2>&1
$PY scripts/probes/offline_fit.py --run-dir $RUN --round 2 --learning-rate 1e-4 --epochs 8 --eval-every 2 \
  --save $P/p14_r2_smooth_j10.zip --state $P/p14_r2_smooth_j10.state.pt --dataset $O/imitation_dataset.npz \
  > $P/p14_fit_r2_smooth_j10.log 2>&1
[ -f docs/results/fresh300_12obst_3_P14_r2_smooth_j10.json ] || $PY -m sb3_mafcoa evaluate --model $P/p14_r2_smooth_j10.zip \
  --scenario obstacles-3 --obstacles 12 --seed 7100 --episodes 300 --out docs/results/fresh300_12obst_3_P14_r2_smooth_j10 \
  > $P/p14_eval_r2_smooth_j10.log 2>&1
echo "P14b done"
