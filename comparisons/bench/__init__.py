"""Benchmarks (``mbxval bench``): numbers and ratios measured in one process, never asserted."""
