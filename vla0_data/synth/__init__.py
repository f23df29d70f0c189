"""Synthetic recordings made with the real writers, for tests, benchmarks and examples."""
