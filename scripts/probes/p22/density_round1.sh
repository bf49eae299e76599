#!/usr/bin/env bash
# P22 (thirty-first session): one DAgger round (the expert's own rollout, 72,000 rows) after the shipped 6-agent student
# E85 with P21's obstacle-part teacher (E85 behind the safety mask's obstacle part alone, danger_weight 10, miss_weight
# 30), the rows gathered at OBSTACLES obstacles (the task's 12, or more: more of the fatal choices a round), then the
# checkpoint evaluated on P18's probe seeds (300 episodes from 20000 at 12 obstacles, no mask). Two seeds at once.
# TEACHER (default logs/p21/mafcoa-obstacle-mask_obstacles-6.zip, made by
# `python -m sb3_mafcoa shield sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --out ... --set teammates=none`) and
# TNAME (default obstmask) pick another teacher zip.
# Usage: bash scripts/probes/p22/density_round1.sh OBSTACLES SEED_A SEED_B
set -e
cd "$(dirname "$0")/../../.."
O=${1:?obstacles}; A=${2:?seed}; B=${3:?seed}
TEACHER=${TEACHER:-logs/p21/mafcoa-obstacle-mask_obstacles-6.zip}; TNAME=${TNAME:-obstmask}
[ -f "$TEACHER" ] || { echo "no teacher $TEACHER (see the header)" >&2; exit 2; }
NAME=teacher6_lr1e-4_${TNAME}_dw10_miss30; [ "$O" = 12 ] || NAME=${NAME}_o$O
one() {
  bash scripts/probes/p19/mask_teacher.sh 6 $NAME 1 "$1" --set imitation.learning_rate=1e-4 \
    --set "imitation.expert_kwargs={path: $TEACHER}" --set imitation.danger_weight=10 --set imitation.miss_weight=30 \
    --set "env_kwargs={n_obstacles: $O}"
  OMP_NUM_THREADS=1 bash scripts/probes/p18/evaluate_zip.sh \
    logs/exp_p19_${NAME}_s$1/mafcoa/obstacles-6_1/checkpoints/imitation_round_1.zip 6 p19_${NAME}_s$1_r1 | tail -n 1
}
one "$A" & first=$!
one "$B"; wait $first
