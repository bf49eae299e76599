#!/usr/bin/env bash
# P18h (twenty-fifth session): the probe-seed rows of every P18h arm, gathered into docs/results/p18h_probe_seeds.jsonl
# (after evaluate_zip.sh wrote logs/probes/p18f_probe_<NAME>.log for each; N=3 rows are named *_n3*).
set -e
cd "$(dirname "$0")/../../.."
L=logs; S=sb3_mafcoa/checkpoints
PL=$L/exp_plainppomix_lr1e-4_s8/mafcoa/obstacles-6_1; VF=$L/exp_plainppomix_lr1e-4_s8_vf0.01/mafcoa/obstacles-6_1
TV=$L/exp_teachmaskmixcoef5_lr1e-4_s8_vf0.01/mafcoa/obstacles-6_1
C8=$L/exp_p18h_lambda1_nsteps512_s8/mafcoa/obstacles-6_1; C9=$L/exp_p18h_lambda1_nsteps512_s9/mafcoa/obstacles-6_1
D8=$L/exp_p18h_lambda1_nsteps512_batch2048_s8/mafcoa/obstacles-6_1; M8=$L/exp_p18h_markov_pen10_s8/mafcoa/obstacles-6_1
N3C=$L/exp_p18h_n3_control_s8/mafcoa/obstacles-3_1; N3L=$L/exp_p18h_n3_lambda1_nsteps512_s8/mafcoa/obstacles-3_1
N3L9=$L/exp_p18h_n3_lambda1_nsteps512_s9/mafcoa/obstacles-3_1; N3L12=$L/exp_p18h_n3_lambda1_nsteps512_12obst_s8/mafcoa/obstacles-3_1
rows=(P18g_plain_s8_200k=$PL/checkpoints/step_200016.zip)
for run in plain_vf0.01_s8=$VF lambda1_nsteps512_s8=$C8 lambda1_nsteps512_s9=$C9 lambda1_nsteps512_batch2048_s8=$D8 \
    markov_pen10_s8=$M8; do
  rows+=(P18h_${run%%=*}_100k=${run#*=}/checkpoints/step_100032.zip P18h_${run%%=*}_200k=${run#*=}/checkpoints/step_200016.zip)
  rows+=(P18h_${run%%=*}_500k=${run#*=}/checkpoints/step_500016.zip)
done
for run in n3_control_s8=$N3C n3_lambda1_nsteps512_s8=$N3L n3_lambda1_nsteps512_s9=$N3L9 n3_lambda1_nsteps512_12obst_s8=$N3L12; do
  rows+=(P18h_${run%%=*}_100k=${run#*=}/checkpoints/step_100008.zip P18h_${run%%=*}_200k=${run#*=}/checkpoints/step_200016.zip)
  rows+=(P18h_${run%%=*}_500k=${run#*=}/checkpoints/step_500016.zip)
done
rows+=(P18h_teach5_vf0.01_s8_100k=$TV/checkpoints/step_100032.zip P18h_teach5_vf0.01_s8_500k=$TV/checkpoints/step_500016.zip)
rows+=(P18h_lambda1_nsteps512_s8_700k=$C8/checkpoints/step_700032.zip P18h_lambda1_nsteps512_s8_1M=$C8/checkpoints/step_1000032.zip)
rows+=(P18h_n3_lambda1_nsteps512_s8_1M=$N3L/checkpoints/step_1000008.zip P18h_n3_lambda1_nsteps512_s8_1500k=$N3L/checkpoints/step_1500000.zip)
for run in plain_vf0.01_s8=$VF teach5_vf0.01_s8=$TV markov_pen10_s8=$M8 lambda1_nsteps512_s9=$C9; do
  rows+=(P18h_${run%%=*}_final=${run#*=}/obstacles-6.zip)
done
E32=$L/exp_p18h_lambda1_nsteps512_envs32_s8/mafcoa/obstacles-6_1; N3E32=$L/exp_p18h_n3_lambda1_nsteps512_envs32_s8/mafcoa/obstacles-3_1
rows+=(P18h_lambda1_nsteps512_envs32_s8_500k=$E32/checkpoints/step_500160.zip P18h_lambda1_nsteps512_envs32_s8_final=$E32/obstacles-6.zip)
rows+=(P18h_n3_lambda1_nsteps512_envs32_s8_500k=$N3E32/checkpoints/step_500064.zip P18h_n3_lambda1_nsteps512_envs32_s8_1M=$N3E32/checkpoints/step_1000032.zip)
rows+=(P18h_n3_lambda1_nsteps512_envs32_s8_1500k=$N3E32/checkpoints/step_1500000.zip P18h_n3_lambda1_nsteps512_envs32_s8_final=$N3E32/obstacles-3.zip)
rows+=(E86_n3=$S/mafcoa_obstacles-3.zip)
.venv/bin/python scripts/probes/p18/gather_probes.py docs/results/p18h_probe_seeds.jsonl "${rows[@]}"
