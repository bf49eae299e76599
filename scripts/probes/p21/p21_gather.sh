#!/usr/bin/env bash
# P21 (thirtieth session): the probe-seed rows of every P21 arm (imitation.collision_weight=30, the rows up to 6
# steps before a collision weighted 30x; the teacher behind the mask's obstacle part alone, with and without the
# danger and miss weights; 300 episodes from seed 20000, 12 obstacles, no mask unless the zip carries one, as
# p21_E85_obstacle_mask does; evaluate_zip.sh wrote
# logs/probes/p18f_probe_<NAME>.log for each) into docs/results/p21_probe_seeds.jsonl (a missing log is an error),
# and collision_rows.py's agreement on each run's stored rows before a collision into
# docs/results/p21_collision_rows.jsonl.
set -e
cd "$(dirname "$0")/../../.."
L=logs
rows=()
source scripts/probes/probe_args.sh  # add_rounds
add_rounds teacher6_lr1e-4_cw30_s8 6 1 2 3
add_rounds teacher6_lr1e-4_cw30_s9 6 1 2 3
add_rounds rounds_planner_cw30_s8 6 1 2
add_rounds rounds_planner_cw30_s9 6 1 2
add_rounds teacher6_lr1e-4_obstmask_s8 6 1 2
add_rounds teacher6_lr1e-4_obstmask_s9 6 1 2
add_rounds teacher6_lr1e-4_obstmask_dw10_miss30_s8 6 1 2
add_rounds teacher6_lr1e-4_obstmask_dw10_miss30_s9 6 1 2
add_rounds teacher6_lr1e-4_obstmask_dw10_miss30_envs64_s8 6 1 2 3
add_rounds teacher6_lr1e-4_obstmask_dw10_miss30_envs64_s9 6 1 2
# E85 behind the mask's obstacle part alone (python -m sb3_mafcoa shield ... --set teammates=none)
rows+=(p21_E85_obstacle_mask=logs/p21/mafcoa-obstacle-mask_obstacles-6.zip)
.venv/bin/python scripts/probes/p18/gather_probes.py docs/results/p21_probe_seeds.jsonl "${rows[@]}"
E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip
for run in teacher6_lr1e-4_cw30_s8:3 teacher6_lr1e-4_cw30_s9:3 rounds_planner_cw30_s8:2 rounds_planner_cw30_s9:2; do
  R=$L/exp_p19_${run%:*}/mafcoa/obstacles-6_1; models=(--model E85=$E85)
  for k in $(seq ${run#*:}); do models+=(--model r$k=$R/checkpoints/imitation_round_$k.zip); done
  .venv/bin/python scripts/probes/p21/collision_rows.py --run $R "${models[@]}"
done > docs/results/p21_collision_rows.jsonl
