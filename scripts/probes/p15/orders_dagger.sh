#!/usr/bin/env bash
# P15 (seventeenth session): E92's (6 agents) or E93's (3 agents) command from the thirteenth session, with the
# planner's DAgger targets and regrets averaged over the index order and its reverse (expert_kwargs.average_orders).
# Same seed (8), start (the shipped model) and schedule as E92/E93, so their rounds are the controls.
# Usage: bash scripts/probes/p15/orders_dagger.sh 6 3 [mafcoa|original [SEED [averaged|index]]]   (agents, rounds, algo:
# the original method starts from the shipped original_obstacles-N, the equal-budget twin; seed, default 8; `index`
# is the control, E92's/E93's command itself, under logs/exp_bigrounds_s<SEED>). Resumable: rerun the same command, or
# with more rounds to add rounds to a finished run.
set -e
cd "$(dirname "$0")/../../.."
N=${1:?agents (3 or 6)}; ROUNDS=${2:?rounds}; ALGO=${3:-mafcoa}; SEED=${4:-8}; TARGETS=${5:-averaged}
case $N in 6) STEPS=1500 ;; 3) STEPS=3000 ;; *) echo "agents must be 3 or 6" >&2; exit 2 ;; esac
case $TARGETS in
  averaged) ROOT=logs/exp_orders_s$SEED; EXPERT="agent_margin: 0.14, average_orders: true" ;;
  index) ROOT=logs/exp_bigrounds_s$SEED; EXPERT="agent_margin: 0.14" ;;
  *) echo "targets must be averaged or index" >&2; exit 2 ;;
esac
RUN=$ROOT/$ALGO/obstacles-${N}_1
LOG=logs/probes/p15_orders_${ALGO}_$N.log; [ $SEED = 8 ] && [ $TARGETS = averaged ] || LOG=logs/probes/p15_${TARGETS}_${ALGO}_${N}_s$SEED.log
mkdir -p logs/probes
extra=""; [ -d $RUN ] && extra="--resume --run-dir $RUN"
.venv/bin/python -m sb3_mafcoa train --algo $ALGO --scenario obstacles-$N --log-root $ROOT $extra --set seed=$SEED \
  --set n_timesteps=0 --set final_eval_episodes=10 --set torch_threads=1 \
  --set init_from=sb3_mafcoa/checkpoints/${ALGO}_obstacles-$N.zip --set "env_kwargs={n_obstacles: 12}" \
  --set "imitation={expert: planner, expert_kwargs: {$EXPERT}, soft_labels: 0.05, regret_weight: 10, iterations: $ROUNDS, steps_per_iteration: $STEPS, epochs: 10, batch_size: 256, augment_symmetries: true}" \
  >> $LOG 2>&1
