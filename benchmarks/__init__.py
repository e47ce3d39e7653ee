"""Benchmarks and their peers (run with scripts/bench.sh); not part of the installed package."""
