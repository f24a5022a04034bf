"""Command-line tools behind ``nao-walk`` (gains, figures, benchmarks, demo, bags)."""
