#!/usr/bin/env bash
# Sets everything up from nothing and runs the whole test suite, in two pytest-xdist workers (each
# with its own share of ROS domain ids: flex_instrument_sim.ros.graph; a worker that runs out of tests
# takes some of the other's). Extra arguments go to
# pytest (-n 0 runs it in one process).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
exec .venv/bin/python -m pytest -q -n 2 --dist worksteal "$@"
