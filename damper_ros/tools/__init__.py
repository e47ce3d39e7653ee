"""Command-line tools: the offline simulator and the live demo."""
