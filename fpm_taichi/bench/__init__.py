"""Benchmarks: kernels, stage skipping and the cost of a step against particle count."""
