#!/usr/bin/env bash
# P20 (twenty-seventh session): the probe-seed rows of every P20 arm (300 episodes from seed 20000, 12 obstacles, no
# mask; evaluate_zip.sh wrote logs/probes/p18f_probe_<NAME>.log for each) into docs/results/p20_probe_seeds.jsonl, and
# capped_rows.py's shares of capped choices on the miss-weight run's stored rows (seed 8) into
# docs/results/p20_capped_rows.jsonl.
set -e
cd "$(dirname "$0")/../../.."
L=logs
rows=()
source scripts/probes/probe_args.sh  # add_rounds
add_rounds teacher6_lr1e-4_vc0_s8 6 1
add_rounds teacher6_lr1e-4_miss30_s8 6 1 2
add_rounds teacher6_lr1e-4_miss30_s9 6 1 2
add_rounds rounds_planner_s9 6 1 2
add_rounds rounds_planner-shielded_s9 6 1 2
.venv/bin/python scripts/probes/p18/gather_probes.py docs/results/p20_probe_seeds.jsonl "${rows[@]}"
R=$L/exp_p19_teacher6_lr1e-4_miss30_s8/mafcoa/obstacles-6_1
C=$L/exp_p19_teacher6_lr1e-4_s8/mafcoa/obstacles-6_1/checkpoints
.venv/bin/python scripts/probes/p20/capped_rows.py --run $R --model E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
  --model control_r1=$C/imitation_round_1.zip --model control_r2=$C/imitation_round_2.zip \
  --model miss30_r1=$R/checkpoints/imitation_round_1.zip --model miss30_r2=$R/checkpoints/imitation_round_2.zip \
  > docs/results/p20_capped_rows.jsonl
R=$L/exp_p19_rounds_planner-shielded_s8/mafcoa/obstacles-6_1/checkpoints
C=$L/exp_p19_rounds_planner_s8/mafcoa/obstacles-6_1/checkpoints
[ -s docs/results/p20_capped_rows_planner_s8.jsonl ] || .venv/bin/python scripts/probes/p20/capped_rows.py \
  --run $L/exp_p19_rounds_planner-shielded_s8/mafcoa/obstacles-6_1 --model E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
  --model shielded_r1=$R/imitation_round_1.zip --model shielded_r2=$R/imitation_round_2.zip \
  --model shielded_r3=$R/imitation_round_3.zip --model planner_r1=$C/imitation_round_1.zip \
  --model planner_r2=$C/imitation_round_2.zip > docs/results/p20_capped_rows_planner_s8.jsonl
# behind the shipped mask, on the probe seeds: logs/probes/p20_masked_<name>.log (written by p20_masked.sh)
cat $L/probes/p20_masked_{E85,ps_s8_r2,ps_s9_r2,pl_s9_r2}.log | grep '^{' > docs/results/p20_masked_probe_seeds.jsonl
