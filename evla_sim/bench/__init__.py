"""Benchmarks and the ``evla-bench`` command line."""
