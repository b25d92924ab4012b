#!/usr/bin/env bash
# The project's test command: set up the venv when missing, lint, then run the whole suite.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/setup_venv.sh"
. "$here/scripts/env.sh"
cd "$here"
ruff check delay_rl_ros test launch setup.py
# Each test run gets its own DDS domain; tests that start nodes pick their own on top of this.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}"
# Two workers (pytest-xdist): most tests wait on node processes, so a second runs in the wait.
# The tests with wall-clock bounds of milliseconds (marker "serial", test/conftest.py) run
# afterwards, alone on the machine.
# DELAY_RL_TEST_WORKERS=0 runs the first part in this one process. Exit 5 (no test selected,
# e.g. a file with no serial test) is not a failure.
status=0
python -m pytest -q -n "${DELAY_RL_TEST_WORKERS:-2}" --dist loadgroup \
  -m "not slow and not serial" "$@" || status=$?
[ "$status" -eq 5 ] && status=0
serial=0
python -m pytest -q -m "serial and not slow" "$@" || serial=$?
[ "$serial" -eq 5 ] && serial=0
[ "$status" -ne 0 ] && exit "$status"
exit "$serial"
