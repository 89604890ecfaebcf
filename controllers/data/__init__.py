"""Tuned default gains (JSON), written by ``python -m benchmarks.training.tune``."""
