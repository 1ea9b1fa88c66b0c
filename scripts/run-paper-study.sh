#!/usr/bin/env bash
# Sets everything up and runs the main job on the packaged default: the paper's insertion into
# the 90 deg arc, writing its time series, summary and figures to results/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
exec .venv/bin/flex-instrument-sim simulate insertion_arc_mu0.yaml --out results/insertion_arc_mu0 "$@"
