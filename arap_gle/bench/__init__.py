"""Benchmarks (``arap-gle bench WHAT``): each module times one thing side by side with
its peer in one process and returns a :class:`~arap_gle.bench.harness.BenchResult`."""
