#!/usr/bin/env bash
# P22 (thirty-first session): the probe-seed rows of every P22 arm (300 episodes from seed 20000, 12 obstacles, no mask
# unless the zip carries one; evaluate_zip.sh, or density_round1.sh through it, wrote logs/probes/p18f_probe_<NAME>.log
# for each) into docs/results/p22_probe_seeds.jsonl (a missing log is an error). The held-out rows are heldout.sh's
# docs/results/p22_fresh300_*.json; the learned-mask rows are learned_mask.sh's docs/results/p22_learned_mask.jsonl
# and learned_mask_dagger.sh's docs/results/p22_learned_mask_dagger.jsonl (learned_mask_seeds.sh: p22_learned_mask_seeds.jsonl).
set -e
cd "$(dirname "$0")/../../.."
rows=()
source scripts/probes/probe_args.sh  # add_rounds
T=teacher6_lr1e-4_obstmask_dw10_miss30
for s in 8 9 10 11 12 13; do add_rounds ${T}_s$s 6 1; done
add_rounds ${T}_o24_s8 6 1 2
add_rounds ${T}_o24_s9 6 1 2
for s in 10 11 12 13; do add_rounds ${T}_o24_s$s 6 1; done
for s in 8 9; do add_rounds ${T}_o18_s$s 6 1; add_rounds ${T}_o36_s$s 6 1; done
add_rounds ${T}_o24_envs64_s8 6 1
for s in 8 9; do add_rounds teacher6_lr1e-4_velmask_dw10_miss30_o24_s$s 6 1; add_rounds teacher6_lr1e-4_o24_s$s 6 1; done
# E85 behind the mask's obstacle part and velocity teammate rule (python -m sb3_mafcoa shield ... --set teammates=velocity)
rows+=(p22_E85_velocity_mask=logs/p22/mafcoa-velocity-mask_obstacles-6.zip)
.venv/bin/python scripts/probes/p18/gather_probes.py docs/results/p22_probe_seeds.jsonl "${rows[@]}"
