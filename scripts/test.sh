#!/usr/bin/env bash
# The test command: install (if needed) then run the whole pytest suite on both cores.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m pytest -n 2 "$@"
