#!/usr/bin/env bash
# P29 (thirty-eighth session): a shipped checkpoint with a contact part on the Table 1 grid (100 episodes a cell from
# seed 1000: docs/results/table1_NAME.{json,md}) and on 300 episodes at 12 obstacles from each of seeds 20000, 7100
# and 40000 with P18's failures by cause (docs/results/p29_causes_NAME.jsonl).
# Usage: evaluate_contact.sh NAME N, e.g. evaluate_contact.sh mafcoa-veto-contact_obstacles-3 3
# PREFIX (default p29) names the by-cause file's prefix; scripts/probes/p30/evaluate.sh sets it to p30.
set -e
cd "$(dirname "$0")/../../.."
NAME=${1:?usage: evaluate_contact.sh NAME N}; N=${2:?usage: evaluate_contact.sh NAME N}
PY=.venv/bin/python
M=sb3_mafcoa/checkpoints/$NAME.zip
$PY scripts/probes/p23/thresholds.py --model $M --thresholds 0.5 | tee docs/results/${PREFIX:-p29}_causes_$NAME.jsonl
$PY -m sb3_mafcoa table --model "${NAME%%_*}=$M" --agents $N --no-classical --out docs/results/table1_$NAME
