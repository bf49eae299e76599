#!/usr/bin/env bash
# P18g (twenty-fourth session): the probe-seed rows of every P18g arm, gathered into docs/results/p18g_probe_seeds.jsonl
# (after evaluate_zip.sh / evaluate_unmasked.sh wrote logs/probes/p18f_probe_<NAME>.log for each).
set -e
cd "$(dirname "$0")/../../.."
P=logs/probes/p18g; M=logs/exp_shieldppomixcoef5_lr1e-4_s8/mafcoa/obstacles-6_1
T5=logs/exp_teachmaskmixcoef5_lr1e-4_s8/mafcoa/obstacles-6_1; T50=logs/exp_teachmaskmixcoef50_lr1e-4_s8/mafcoa/obstacles-6_1
T5012=logs/exp_teachmaskmixcoef50_lr1e-4_s8_12obst/mafcoa/obstacles-6_1; PL=logs/exp_plainppomix_lr1e-4_s8/mafcoa/obstacles-6_1
PW=logs/exp_plainppomix_lr1e-4_s8_warmup100000/mafcoa/obstacles-6_1; TW=logs/exp_teachmaskmixcoef5_lr1e-4_s8_warmup100000/mafcoa/obstacles-6_1
.venv/bin/python scripts/probes/p18/gather_probes.py docs/results/p18g_probe_seeds.jsonl \
 E85_unmasked=$P/E85_unmasked.zip E75_unmasked=$P/E75_unmasked.zip \
 P18f_s8_1M_unmasked=$P/P18f_s8_1M_unmasked.zip P18f_s9_1M_unmasked=$P/P18f_s9_1M_unmasked.zip \
 P18f_original_s8_1M_unmasked=$P/P18f_original_s8_1M_unmasked.zip \
 P18g_coef1_s8_300k_unmasked=$P/P18g_coef1_s8_300k_unmasked.zip P18g_coef5_s8_300k_unmasked=$P/P18g_coef5_s8_300k_unmasked.zip \
 P18g_coef5_s8_1M=$M/obstacles-6.zip P18g_coef5_s8_1M_unmasked=$P/P18g_coef5_s8_1M_unmasked.zip \
 P18g_plain_s8_100k=$PL/checkpoints/step_100032.zip P18g_plain_s8_500k=$PL/checkpoints/step_500016.zip \
 P18g_plain_s8_1M=$PL/obstacles-6.zip P18g_plain_s8_1M_masked=$P/P18g_plain_s8_1M_masked.zip \
 P18g_teach5_s8_100k=$T5/checkpoints/step_100032.zip P18g_teach5_s8_400k=$T5/checkpoints/step_400032.zip \
 P18g_teach5_s8_500k=$T5/checkpoints/step_500016.zip P18g_teach5_s8_best=$T5/best_model.zip \
 P18g_teach5_s8_1M=$T5/obstacles-6.zip P18g_teach5_s8_1M_masked=$P/P18g_teach5_s8_1M_masked.zip \
 P18g_teach50_s8_1M=$T50/obstacles-6.zip P18g_teach50_12obst_s8_100k=$T5012/checkpoints/step_100032.zip \
 P18g_teach50_12obst_s8_1M=$T5012/obstacles-6.zip \
 P18g_plain_warmup_s8_100k=$PW/checkpoints/step_100032.zip P18g_plain_warmup_s8_200k=$PW/checkpoints/step_200016.zip \
 P18g_plain_warmup_s8_500k=$PW/obstacles-6.zip \
 P18g_teach5_warmup_s8_200k=$TW/checkpoints/step_200016.zip P18g_teach5_warmup_s8_500k=$TW/obstacles-6.zip
