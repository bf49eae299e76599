#!/usr/bin/env bash
# E96 (seventeenth session): independent PPO's policy taught by the planner with E49's recipe (3 agents, seed 0,
# 144k agent-steps), the equal-budget twin of E49 (MAFC-OA) and E55 (the original method); then its Table 1 row.
# Usage: bash scripts/probes/p15/ippo_planner.sh [3|6]   (6: E48's recipe, seed 1, twin of E48 and E53). Resumable.
set -e
cd "$(dirname "$0")/../../.."
N=${1:-3}
case $N in 3) SEED=0; STEPS=1000 ;; 6) SEED=1; STEPS=500 ;; *) echo "agents must be 3 or 6" >&2; exit 2 ;; esac
ROOT=logs/exp_sym_ippo; RUN=$ROOT/ippo/obstacles-${N}_1
mkdir -p logs/probes
extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
if [ ! -f $RUN/imitation.zip ]; then
  .venv/bin/python -m sb3_mafcoa train --algo ippo --scenario obstacles-$N --log-root $ROOT $extra --set seed=$SEED \
    --set n_timesteps=0 --set final_eval_episodes=10 --set torch_threads=1 \
    --set "imitation={expert: planner, expert_kwargs: {agent_margin: 0.08}, soft_labels: 0.05, regret_weight: 10, iterations: 6, steps_per_iteration: $STEPS, epochs: 10, batch_size: 256, augment_symmetries: true}" \
    >> logs/probes/e96_ippo_$N.log 2>&1
fi
.venv/bin/python -m sb3_mafcoa table --model ippo_planner_sym=$RUN/imitation.zip --agents $N --no-classical \
  --out docs/results/table1_planner_sym_ippo$N >> logs/probes/e96_ippo_$N.log 2>&1
