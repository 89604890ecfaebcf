"""Tuned default gains (JSON), written by ``python -m benchmarks.tune``."""
