"""The simulated station: every device speaking its real protocol, and the aircraft.

Nothing in the daemon imports this package; only the CLI, tests and benchmarks do.
"""
