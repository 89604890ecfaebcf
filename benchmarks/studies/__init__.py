"""Studies behind the tables: ``python -m benchmarks.studies.<name>``."""
