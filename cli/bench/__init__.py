"""Benchmarks: one module per part, each with ``run(quick: bool = False) -> dict`` of JSON-able figures."""
