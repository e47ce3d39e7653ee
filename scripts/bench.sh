#!/usr/bin/env bash
# Run the benchmarks (benchmarks/bench.py, not installed with the package); sets up .venv first.
#   bash scripts/bench.sh               # every section; writes BENCHMARKS.md (about 45 minutes on 2 cores)
#   bash scripts/bench.sh --quick       # small sizes, one repetition; writes out/bench_quick.md
#   bash scripts/bench.sh --soak 600    # the soak of RELIABILITY.md
#   bash scripts/bench.sh --only hil --hil-row 'clock, input, 100 Hz' --hil-reps 8   # chosen hil rows, repeated
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$root/scripts/venv.sh"
cd "$root"
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"  # the benchmarks package and its peers
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec python -m benchmarks.bench "$@"
