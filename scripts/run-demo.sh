#!/usr/bin/env bash
# Sets everything up and runs the main job on the packaged default: the plant node and the
# scenario driver together (the paper's insertion into the 90 deg arc), recorded to MCAP and
# turned into figures in results/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
exec .venv/bin/flex-instrument-sim demo --out results/demo "$@"
