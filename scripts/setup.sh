#!/usr/bin/env bash
# Create .venv (if missing) and install sb3_mafcoa with its test extras, torch pinned by
# constraints.txt. Idempotent: a second run only checks the install.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.sb3_mafcoa-installed
if [ ! -f "$stamp" ] || [ setup.cfg -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -c constraints.txt -e ".[test,bench,sweep]"
  touch "$stamp"
fi
