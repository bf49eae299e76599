#!/usr/bin/env bash
# The main job: install (if needed), train MAFC-OA on the default scenario with a progress bar,
# evaluate it and write a GIF. Extra arguments go to `sb3_mafcoa train`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m sb3_mafcoa main "$@"
