"""Benchmarks: each compares the toolkit with a baseline in the same run and reports the ratio.

Run with ``make bench`` (or ``python -m benchmarks --out FILE``). Absolute times on shared
machines are noise; the ratios are the result.
"""
