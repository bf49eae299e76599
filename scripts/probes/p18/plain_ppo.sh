#!/usr/bin/env bash
# P18h (twenty-fifth session): plain PPO (no mask) from the shipped N-agent MAFC-OA (N=6: E85, N=3: E86) with P18f's
# settings (the scenario's 1-12 obstacle mix, lr 1e-4, no entropy bonus, eval every 50k on 30 episodes), plus any
# further `--set key=value` given after SEED: for N=6 the P18g control (shield_ppo_mix.sh mafcoa STEPS SEED 1e-4 0
# none) with one PPO setting changed. Runs go to logs/exp_p18h_NAME_sSEED/mafcoa/obstacles-N_1, logs to
# logs/probes/p18h_NAME_sSEED.log (NAME should say N for N=3 runs).
# Usage: bash scripts/probes/p18/plain_ppo.sh N NAME TIMESTEPS SEED [--set key=value ...]
# resumable: a second call with the same arguments goes on with train --resume
set -e
cd "$(dirname "$0")/../../.."
N=${1:?agents}; NAME=${2:?name}; STEPS=${3:?timesteps}; SEED=${4:?seed}; shift 4
source scripts/probes/probe_args.sh
check_agents "$N"
check_sets "$@"
ROOT=logs/exp_p18h_${NAME}_s$SEED; LOG=logs/probes/p18h_${NAME}_s$SEED.log; RUN=$ROOT/mafcoa/obstacles-${N}_1
mkdir -p logs/probes
extra=(); [ -d $RUN ] && extra=(--resume --run-dir $RUN)
.venv/bin/python -m sb3_mafcoa train --algo mafcoa --scenario obstacles-$N --log-root $ROOT "${extra[@]}" --no-progress \
  --set seed=$SEED --set n_timesteps=$STEPS --set torch_threads=1 --set eval_freq=50000 --set eval_episodes=30 \
  --set init_from=sb3_mafcoa/checkpoints/mafcoa_obstacles-$N.zip --set policy_kwargs.safety_mask=null \
  --set ppo.learning_rate=1e-4 --set ppo.ent_coef=0.0 "$@" >> $LOG 2>&1
