#!/usr/bin/env bash
# P20 (twenty-seventh session): E85 and the planner-rounds students (round 2) behind the shipped safety mask (the
# settings of sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip), on the probe seeds (300 episodes from 20000, 12
# obstacles): logs/probes/p20_masked_<name>.log, gathered by p20_gather.sh.
set -e
cd "$(dirname "$0")/../../.."
M='{agent_radius: 0.05, step_size: 0.1, lookahead: 6, margin: 0.0, teammates: reach, teammate_margin: 0.0}'
R=logs/exp_p19_rounds
run() {  # NAME ZIP
  [ -s logs/probes/p20_masked_$1.log ] || .venv/bin/python scripts/probes/p18/masked_eval.py --model $2 \
    --scenario obstacles-6 --obstacles 12 --seed 20000 --episodes 300 --mask "$M" --no-baseline > logs/probes/p20_masked_$1.log 2>&1
}
run E85 sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip
run ps_s8_r2 ${R}_planner-shielded_s8/mafcoa/obstacles-6_1/checkpoints/imitation_round_2.zip
run ps_s9_r2 ${R}_planner-shielded_s9/mafcoa/obstacles-6_1/checkpoints/imitation_round_2.zip
run pl_s9_r2 ${R}_planner_s9/mafcoa/obstacles-6_1/checkpoints/imitation_round_2.zip
