"""``teleop-bench``: benchmarks and experiment reproductions. Each suite is one module."""
