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
exec python -m pytest -q "$@"
