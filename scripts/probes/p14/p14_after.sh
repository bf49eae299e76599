#!/usr/bin/env bash
# P14 after the E93 rerun (3 rounds): smooth rounds 1-2's targets, fit round 2's student on original vs
# smoothed targets (lr 1e-4, 8 epochs; held out: round 3's rows), evaluate both on 300 fresh 12-obstacle episodes.
# Every step is resumable: run again to go on.
set -e
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python
RUN=logs/exp_bigrounds_s8/mafcoa/obstacles-3_1
P=logs/probes
for part in 0 1; do
  $PY scripts/probes/smooth_labels.py --run-dir $RUN --rounds 2 --jitter 0.02 --draws 3 \
    --out $P/p14_smooth2 --part $part --parts 2 > $P/p14_smooth_part$part.log 2>&1 &
done
wait
$PY scripts/probes/smooth_labels.py --run-dir $RUN --rounds 2 --jitter 0.02 --draws 3 --out $P/p14_smooth2 --merge \
  > $P/p14_smooth_merge.log 2>&1
fit() {  # name, extra args
  $PY scripts/probes/offline_fit.py --run-dir $RUN --round 2 --learning-rate 1e-4 --epochs 8 --eval-every 2 \
    --save $P/p14_$1.zip --state $P/p14_$1.state.pt "${@:2}" > $P/p14_fit_$1.log 2>&1
}
fit r2_base & fit r2_smooth --dataset $P/p14_smooth2/imitation_dataset.npz & wait
for name in r2_base r2_smooth; do
  [ -f docs/results/fresh300_12obst_3_P14_$name.json ] && continue
  $PY -m sb3_mafcoa evaluate --model $P/p14_$name.zip --scenario obstacles-3 --obstacles 12 --seed 7100 \
    --episodes 300 --out docs/results/fresh300_12obst_3_P14_$name > $P/p14_eval_$name.log 2>&1 &
done
wait
echo "P14 done"
