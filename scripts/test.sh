#!/usr/bin/env bash
# Sets everything up from nothing and runs the whole test suite: first all but the wall_clock tests in
# two pytest-xdist workers (each with its own share of ROS domain ids: flex_instrument_sim.ros.graph; a
# worker that runs out of tests takes some of the other's), then the wall_clock tests (realtime figures
# that a loaded machine moves) in one process, with the machine to themselves. Extra arguments go to
# both runs (a -m selects within each; -n 0 runs the first in one process too). Exits with the first
# run's failure, else the second's; 5 (pytest's "no tests") only when neither run selected any.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
first=0
FLEX_TESTS_WALL_CLOCK=skip .venv/bin/python -m pytest -q -n 2 --dist worksteal --durations=15 "$@" || first=$?
second=0
FLEX_TESTS_WALL_CLOCK=only .venv/bin/python -m pytest -q "$@" -n 0 || second=$?
if [ "$first" -eq 5 ] && [ "$second" -eq 5 ]; then exit 5; fi
if [ "$first" -ne 0 ] && [ "$first" -ne 5 ]; then exit "$first"; fi
if [ "$second" -ne 5 ]; then exit "$second"; fi
exit 0
