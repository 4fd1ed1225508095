"""Benchmarks of each part: ``run(quick=False) -> dict`` of JSON-able figures, aggregated by ``imurig bench``."""
