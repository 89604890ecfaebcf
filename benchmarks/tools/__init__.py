"""Tools: ``python -m benchmarks.tools.get_hpipm``."""
