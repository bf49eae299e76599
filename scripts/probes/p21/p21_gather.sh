#!/usr/bin/env bash
# P21 (twenty-ninth session): the probe-seed rows of every P21 arm (imitation.collision_weight=30, the rows up to 6
# steps before a collision weighted 30x; 300 episodes from seed 20000, 12 obstacles, no mask; evaluate_zip.sh wrote
# logs/probes/p18f_probe_<NAME>.log for each) into docs/results/p21_probe_seeds.jsonl. Arms whose logs are absent
# are left out (pass their names to see an error instead: the gather refuses a missing log).
set -e
cd "$(dirname "$0")/../../.."
L=logs
rows=()
add_rounds() {  # NAME N ROUND...
  local name=$1 n=$2; shift 2
  for k in "$@"; do
    [ -s logs/probes/p18f_probe_p19_${name}_r$k.log ] || continue
    rows+=(p19_${name}_r$k=$L/exp_p19_${name}/mafcoa/obstacles-${n}_1/checkpoints/imitation_round_$k.zip)
  done
}
add_rounds teacher6_lr1e-4_cw30_s8 6 1 2
add_rounds teacher6_lr1e-4_cw30_s9 6 1 2
add_rounds rounds_planner_cw30_s8 6 1 2
add_rounds rounds_planner_cw30_s9 6 1 2
.venv/bin/python scripts/probes/p18/gather_probes.py docs/results/p21_probe_seeds.jsonl "${rows[@]}"
