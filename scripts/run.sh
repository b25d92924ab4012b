#!/usr/bin/env bash
# The project's main job: set up the venv when missing, then measure the live loop's delay,
# train dSARSA(λ) and SARSA(λ) offline at it and deploy both live (see README "Main job").
# Extra arguments go to `delay-rl sim-to-live`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/setup_venv.sh"
. "$here/scripts/env.sh"
cd "$here"
exec delay-rl sim-to-live --out out/main "$@"
