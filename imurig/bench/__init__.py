"""Benchmarks: one module per part, each with ``run(quick=False) -> dict`` of JSON-able figures."""
