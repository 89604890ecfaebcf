"""Reference data of the benchmarks (the source article's tables); see README.md here."""
