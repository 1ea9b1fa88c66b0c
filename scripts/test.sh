#!/usr/bin/env bash
# Sets everything up from nothing and runs the whole test suite: first all but the wall_clock tests in
# two pytest-xdist workers (each with its own share of ROS domain ids: flex_instrument_sim.ros.graph; a
# worker that runs out of tests takes some of the other's), then the wall_clock tests (realtime figures
# that a loaded machine moves) in one process, with the machine to themselves. Extra arguments go to
# both runs (-n 0 runs the first in one process too).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
.venv/bin/python -m pytest -q -n 2 --dist worksteal -m "not wall_clock" "$@"
status=0
.venv/bin/python -m pytest -q -m wall_clock "$@" || status=$?
# 5: the arguments selected no wall_clock test
if [ "$status" -ne 5 ]; then exit "$status"; fi
