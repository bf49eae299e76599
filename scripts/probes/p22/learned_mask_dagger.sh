#!/usr/bin/env bash
# P22 (thirty-first session): learned_mask_dagger.py, the obstacle head refitted on the masked student's own states
# (two rounds of 1000 episodes from seed 50000 after round 0), from the 576,000 stored rows at 24 obstacles and from
# all 3,456,000 (learned_mask.sh's OBST1 and OBST3), the two at once; each round evaluated on 300 episodes from
# seeds 20000, 7100 and 40000. Writes docs/results/p22_learned_mask_dagger.jsonl (576,000 first).
set -e
cd "$(dirname "$0")/../../.."
X=mafcoa/obstacles-6_1; O=logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30
tmp=$(mktemp -d)
run() { OMP_NUM_THREADS=1 .venv/bin/python scripts/probes/p22/learned_mask_dagger.py --rounds 2 \
  --episodes-per-round 1000 --train "$@"; }
run ${O}_o24_envs64_s8/$X > $tmp/1 & first=$!
run ${O}_o24_envs64_s8/$X ${O}_envs64_s8/$X ${O}_envs64_s9/$X > $tmp/3; wait $first
cat $tmp/1 $tmp/3 > docs/results/p22_learned_mask_dagger.jsonl
rm -r $tmp
cat docs/results/p22_learned_mask_dagger.jsonl
