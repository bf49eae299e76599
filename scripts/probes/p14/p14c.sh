#!/usr/bin/env bash
# P14c (6 agents): E92's command (13th session) with 2 rounds, then round 1's student fitted on round 1's rows with
# the planner's targets (control) and with them averaged over the team in both index orders (--reverse-order),
# 8 epochs at 1e-4, held out: round 2's rows; both evaluated on 300 fresh 12-obstacle episodes. Resumable.
set -e
cd "$(dirname "$0")/../../.."
mkdir -p logs/probes
PY=.venv/bin/python
RUN=logs/exp_bigrounds_s8/mafcoa/obstacles-6_1
P=logs/probes
if ! grep -qs "round 2/2" $P/p14c_e92.log; then
  extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
  $PY -m sb3_mafcoa train --algo mafcoa --scenario obstacles-6 --log-root logs/exp_bigrounds_s8 $extra --set seed=8 \
    --set n_timesteps=0 --set final_eval_episodes=10 --set torch_threads=1 --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
    --set "env_kwargs={n_obstacles: 12}" \
    --set "imitation={expert: planner, expert_kwargs: {agent_margin: 0.14}, soft_labels: 0.05, regret_weight: 10, iterations: 2, steps_per_iteration: 1500, epochs: 10, batch_size: 256, augment_symmetries: true}" \
    >> $P/p14c_e92.log 2>&1
fi
O=$P/p14c_orders1
for part in 0 1; do
  $PY scripts/probes/smooth_labels.py --run-dir $RUN --rounds 1 --draws 0 --reverse-order \
    --out $O --part $part --parts 2 > $P/p14c_smooth_part$part.log 2>&1 &
done
wait
$PY scripts/probes/smooth_labels.py --run-dir $RUN --rounds 1 --draws 0 --reverse-order --out $O --merge > $P/p14c_smooth_merge.log 2>&1
fit() {  # name, extra args
  $PY scripts/probes/offline_fit.py --run-dir $RUN --round 1 --learning-rate 1e-4 --epochs 8 --eval-every 2 \
    --save $P/p14c_$1.zip --state $P/p14c_$1.state.pt "${@:2}" > $P/p14c_fit_$1.log 2>&1
}
fit r1_base & fit r1_orders --dataset $O/imitation_dataset.npz & wait
for name in r1_base r1_orders; do
  [ -f docs/results/fresh300_12obst_6_P14c_$name.json ] && continue
  $PY -m sb3_mafcoa evaluate --model $P/p14c_$name.zip --scenario obstacles-6 --obstacles 12 --seed 7100 \
    --episodes 300 --out docs/results/fresh300_12obst_6_P14c_$name > $P/p14c_eval_$name.log 2>&1 &
done
wait
echo "P14c done"
