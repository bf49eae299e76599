#!/usr/bin/env bash
# P22 (thirty-first session): veto_learnability.py (offline: can a head on E85's features predict the obstacle part's
# removals on another run's rows?) with and without extra weight on the student's own vetoed choices, then
# learned_mask.py (closed loop: E85 with the actions such heads flag removed; 300 episodes each from seeds 20000, 7100
# and 40000 at 12 obstacles) for six heads, two runs at once. The stored rows are those of P21's and P22's runs
# (logs/exp_p19_*; the obstacle-part teacher's for the obstacle heads, the full-mask teacher's for the full heads).
# Writes docs/results/p22_veto_learnability.jsonl and docs/results/p22_learned_mask.jsonl (in the order below).
set -e
cd "$(dirname "$0")/../../.."
PY=.venv/bin/python; X=mafcoa/obstacles-6_1
O=logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30; F=logs/exp_p19_teacher6_lr1e-4
OBST1=(${O}_o24_envs64_s8/$X)                                    # 576,000 rows at 24 obstacles
OBST3=(${O}_o24_envs64_s8/$X ${O}_envs64_s8/$X ${O}_envs64_s9/$X)  # and 1,728,000 + 1,152,000 at 12
FULL=(${F}_cw30_s8/$X ${F}_cw30_s9/$X ${F}_o24_s8/$X ${F}_o24_s9/$X)  # the full mask's removals, 576,000 rows
tmp=$(mktemp -d)
for w in 1 30; do
  $PY scripts/probes/p22/veto_learnability.py --train ${OBST1[0]} --test ${O}_envs64_s8/$X:576000:1152000 \
    --fatal-weight $w > $tmp/offline_$w
done
cat $tmp/offline_1 $tmp/offline_30 > docs/results/p22_veto_learnability.jsonl
mask() { OMP_NUM_THREADS=1 $PY scripts/probes/p22/learned_mask.py "$@"; }
mask --train "${OBST1[@]}" --threshold 0.5 0.2 > $tmp/1 & first=$!
mask --train "${FULL[@]}" > $tmp/2; wait $first
mask --train "${OBST3[@]}" > $tmp/3 & first=$!
mask --train "${OBST3[@]}" --also-train "${FULL[@]}" > $tmp/4; wait $first
mask --train "${OBST3[@]}" --fatal-weight 30 > $tmp/5 & first=$!
mask --train "${OBST3[@]}" --also-train "${FULL[@]}" --fatal-weight 30 > $tmp/6; wait $first
cat $tmp/1 $tmp/2 $tmp/3 $tmp/4 $tmp/5 $tmp/6 > docs/results/p22_learned_mask.jsonl
rm -r $tmp
