"""Tuned defaults in the article's setting (``sports-boundary-article-v1``), written by
``python -m benchmarks.training.tune --scenario sports-boundary-article-v1 --write-defaults``."""
