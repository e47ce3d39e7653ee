#!/usr/bin/env bash
# Run the whole test suite, the long tests included (sets up .venv first if needed). Extra
# arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/venv.sh"
cd "$root"
# Isolate DDS: a per-run domain id (the fixtures also pick one per test) and loopback only.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 200 + 1 ))}"
exec python -m pytest -q --long "$@"
