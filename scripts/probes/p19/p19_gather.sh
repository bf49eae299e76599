#!/usr/bin/env bash
# P19 (twenty-sixth session): the probe-seed rows of every P19 arm (300 episodes from seed 20000, 12 obstacles, no mask;
# evaluate_zip.sh wrote logs/probes/p18f_probe_<NAME>.log for each), gathered into docs/results/p19_probe_seeds.jsonl,
# and the temperature probe's rows (temperature_eval.py) into docs/results/p19_temperature.jsonl.
set -e
cd "$(dirname "$0")/../../.."
L=logs
rows=()
for run in p19_anchor1_s8 p19_sharpT025_s8 p19_sharpT025_bonus50_pen10_s8; do
  R=$L/exp_p18h_$run/mafcoa/obstacles-6_1/checkpoints
  for k in 100032 200016 500016; do rows+=(${run}_$k=$R/step_$k.zip); done
done
R=$L/exp_p18h_n3_p19_sharpT025_s8/mafcoa/obstacles-3_1/checkpoints
for k in 100008 200016 500016; do rows+=(n3_p19_sharpT025_s8_$k=$R/step_$k.zip); done
source scripts/probes/probe_args.sh  # add_rounds
add_rounds teacher3_s8 3 1 2 3 4
add_rounds teacher3_sharp_regret_lr3e-4_s8 3 1 2 4
add_rounds teacher3_danger10_s8 3 1 2 3 4
add_rounds teacher6_s8 6 1 3
add_rounds teacher6_lr1e-4_s8 6 1 2 3
add_rounds teacher6_lr1e-4_s9 6 1 2
add_rounds teacher6_lr1e-4_danger10_s8 6 1 2
add_rounds rounds_planner_s8 6 1 2
add_rounds rounds_planner-shielded_s8 6 1 2 3
.venv/bin/python scripts/probes/p18/gather_probes.py docs/results/p19_probe_seeds.jsonl "${rows[@]}"
cat $L/probes/p19_temperature_6.log $L/probes/p19_temperature_3.log | grep '^{' > docs/results/p19_temperature.jsonl
