"""Tuning and training on their own seeds: ``python -m benchmarks.training.<name>``."""
