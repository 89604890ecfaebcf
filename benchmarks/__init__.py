"""Benchmarks of usvopt: Table 5, Table 4, figures, tuning and training commands."""
