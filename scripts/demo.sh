#!/usr/bin/env bash
# The main job: damper_node with config/damper.yaml against the built-in rig (Case 2 at 1 kHz),
# live over DDS, with a status line twice a second and a plot at the end (out/damper_demo.png).
# Sets up .venv first if needed. Extra arguments go to damper_demo (e.g. --case 3).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/venv.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec damper_demo --params "$root/config/damper.yaml" --plot "$root/out/damper_demo.png" "$@"
