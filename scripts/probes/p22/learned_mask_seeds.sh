#!/usr/bin/env bash
# P22 (thirty-first session): learned_mask.py's best head (the obstacle head on all 3,456,000 stored rows, learned_mask.sh's
# OBST3; its seed 0 is in docs/results/p22_learned_mask.jsonl) with head seeds 1 and 2, the two at once: how much of
# the learned mask's gain is the head's own fit noise. Writes docs/results/p22_learned_mask_seeds.jsonl.
set -e
cd "$(dirname "$0")/../../.."
X=mafcoa/obstacles-6_1; O=logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30
OBST3=(${O}_o24_envs64_s8/$X ${O}_envs64_s8/$X ${O}_envs64_s9/$X)
tmp=$(mktemp -d)
mask() { OMP_NUM_THREADS=1 .venv/bin/python scripts/probes/p22/learned_mask.py --train "${OBST3[@]}" --seed "$1"; }
mask 1 > $tmp/1 & first=$!
mask 2 > $tmp/2; wait $first
cat $tmp/1 $tmp/2 > docs/results/p22_learned_mask_seeds.jsonl
rm -r $tmp
