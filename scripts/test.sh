#!/usr/bin/env bash
# Run the test suite (sets up .venv first if needed). Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/venv.sh"
cd "$root"
# Isolate DDS: a per-run domain id (the fixtures also pick one per test) and loopback only.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 200 + 1 ))}"
# Where a C compiler is, the compiled kernel must have been built (venv.sh compiles it): its
# tests then fail rather than skip.  Without one the package runs its Python loops.
if command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1; then
  export DAMPER_ROS_REQUIRE_KERNEL=1
fi
exec python -m pytest -q "$@"
