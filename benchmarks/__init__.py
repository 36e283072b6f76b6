"""Benchmarks of jaxskills (not installed with the package): `python -m benchmarks.run --suite NAME --out DIR`."""
