#!/usr/bin/env bash
# Sets everything up, then starts a Meshcat teleop session on the default scenario.
# Extra arguments go to `teleop-drake run`, e.g. `bash scripts/run.sh --input keyboard --config 2`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/teleop-drake run "$@"
