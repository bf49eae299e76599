#!/usr/bin/env bash
# The test command: install (if needed) then run the whole suite on both cores:
# tests/ and the example notebooks (nbmake), the notebooks with a tiny budget.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SB3_MAFCOA_TINY=1
exec .venv/bin/python -m pytest -n 2 --nbmake tests examples "$@"
